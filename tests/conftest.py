"""Test-session settings shared by every test module."""

import os

# Two pytest workers share the machine's cores: every run whose config leaves ``threads``
# unset updates on one torch thread, whatever the environment of the test session says.
os.environ["CASNET_WARP_THREADS"] = "1"
