"""The simulated rig (optional extra ``sim``: mujoco, imageio, imageio-ffmpeg).

A right Allegro hand fixed palm-down above a table in MuJoCo, three fixed cameras, and tasks
with randomised, parameterised objects. It records scripted-teacher demonstrations as ROS 2
MCAP files (``recorder.record``) and scores any ``PolicyLike`` in closed loop
(``evaluate.evaluate``). Modules:

- ``hand_mjcf`` / ``scene``: the MJCF (hand kinematics, table, cameras)
- ``world``: one compiled model with its state, PD targets and cameras; ``render``: drawing
- ``objects``, ``tasks``: object catalogues (train / unseen) and the task registry
- ``teacher``, ``kinematics``: human-like scripted motion and fingertip IK
- ``rosbag``, ``recorder``: rosbag2-style MCAP writing and ``holodex sim record``
- ``evaluate``, ``references``, ``video``: ``holodex sim eval``

Importing ``world`` (or anything that renders) selects a headless OpenGL backend first; see
``gl``.
"""
