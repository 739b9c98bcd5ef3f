"""Demonstrations: the on-disk format (``format``), intent features (``features``),
a synthetic generator (``synth``), labelling (``label``) and motion onset (``onset``).

See docs/demonstrations.md. Import the submodules; this package imports nothing,
so the layer-1 format stays light.
"""
