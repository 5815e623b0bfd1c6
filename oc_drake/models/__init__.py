"""Robot and scene descriptions: the G1, objects, `SceneSpec`, and the Drake and MuJoCo builders.

Import the builders from their modules (`drake_builder`, `mujoco_builder`): they pull in the
simulators, which the pure cores must not.
"""
