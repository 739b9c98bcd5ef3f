"""Planner mode: robot actions (ProMPs) chosen by an action grammar and a haptic model.

Algorithm S1 of Edmonds et al. 2019 over ``hrc.gep``'s Earley columns
(``planner``), the embodied haptic model under onnxruntime (``haptic_model``,
its metadata ``haptic_spec``), tasks on disk (``task``), the trajectories of a
plan and the closed loop (``runner``), the grasping sim arm (``sim_world``) and
building a task from demonstrations (``build``, needs the train extra).
docs/planner.md. No torch here: training is ``hrc.train.haptic``.
"""
