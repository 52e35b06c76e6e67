"""casnet-warp: one control policy for a whole family of robots (CASNET), on Warp physics."""

__version__ = "0.1.0"
