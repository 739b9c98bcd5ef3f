"""Motion capture: fingertip samples in the table frame, from Vicon, a simulation or a capture.

``sample`` (the types), ``record`` (their capture body), ``table`` (the table
frame), ``occlusion`` (filling occluded markers) and ``config`` are sans-IO
models; ``source`` is the facade (``open_mocap_source``) over the ``sim``,
``vicon`` and ``replay`` backends. docs/mocap.md describes them.
"""
