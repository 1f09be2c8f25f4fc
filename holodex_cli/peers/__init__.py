"""Peers in the rig: LeRobot's ACT and Diffusion Policy trained on a holodex dataset.

``train`` exports the dataset to LeRobot v3 (``io.lerobot_export``) and trains the policy with
lerobot's own model, normalisation processors and optimiser preset in holodex's loop (progress,
checkpoints, ``--resume``); the output folder is lerobot's pretrained-model folder (``config.json``,
``model.safetensors``, the pre/post-processors) plus holodex's ``holodex.json``. ``policy`` loads
such a folder (ours, or one that ``lerobot-train`` wrote on an exported dataset) as a
``holodex_cli.policy.PolicyLike`` the sim scores. Everything here needs the ``lerobot`` extra;
``config`` alone does not.
"""
