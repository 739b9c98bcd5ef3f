"""hrc: human-robot collaboration from demonstration.

A human-side daemon streams a pressure glove and motion capture as fixed-layout
UDP datagrams; a robot-side daemon infers intent and drives an arm.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
