"""The 250 Hz servo loop: absolute deadlines, per-tick safety limits, stall handling.

See docs/servo.md.
"""
