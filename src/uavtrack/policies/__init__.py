"""Trained policies outside training, one module per job:

- ``saved.py``: where a saved policy lies (a run directory, its ``policy.json``, a curriculum
  directory, ``pretrained:NAME``) and the task and world it flies in;
- ``load.py``: loading one with torch (:func:`~uavtrack.policies.load.load_policy`,
  :class:`~uavtrack.policies.load.LoadedPolicy`);
- ``export.py``: one agent's actor for an onboard computer (safetensors or ONNX, with its card);
- ``source.py``: any policy argument (a saved policy, an actor card, ONNX, a Stable-Baselines3
  file), with or without torch;
- ``pretrained.py``: the shipped policies (their files: the package folder
  ``uavtrack/pretrained/NAME``); ``shipping.py``: making one from a finished run.

Loading without torch, and running an exported actor, is :mod:`uavtrack.onboard` (the
deployable runtime: NumPy and safetensors alone). Importing this package imports no torch (only
``load.py`` and ``export.py`` do); the old paths ``uavtrack.policy``, ``uavtrack.policy_source``,
``uavtrack.saved_policy`` and ``uavtrack.pretrained`` re-export these modules' names."""
