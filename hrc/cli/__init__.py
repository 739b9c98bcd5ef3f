"""Command-line entry points: ``hrc-human`` and ``hrc-robot``."""
