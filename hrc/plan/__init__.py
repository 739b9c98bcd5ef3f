"""Planner mode: robot actions (ProMPs) chosen by an action grammar and a haptic model.

Algorithm S1 of Edmonds et al. 2019 over ``hrc.gep``'s Earley columns
(``planner``), the embodied haptic model under onnxruntime (``haptic_model``),
tasks on disk (``task``) and the trajectories of a plan (``runner``).
docs/planner.md. No torch here: training is ``hrc.train.haptic``.
"""
