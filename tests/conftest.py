"""Test-session settings shared by every test module."""

import os

# Two pytest workers share the machine's cores: a run whose config leaves ``threads`` unset
# would otherwise take every core for its updates in each worker.
os.environ.setdefault("CASNET_WARP_THREADS", "1")
