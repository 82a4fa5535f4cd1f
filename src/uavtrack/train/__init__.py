"""Training: one run of K agents, what it saves, and the curriculum of runs (docs/model.md §4).

- ``settings.py``: :class:`TrainSettings`, how long a run trains and which policy it delivers;
- ``trainer.py``: :func:`train`, a run from start or resumed, with the loop it needs;
- ``run.py``: :class:`TrainingRun`, a run's worlds and learner composed with the parts both
  loops share, and the driver of a loop between evaluations and checkpoints;
- ``recorder.py``: metrics.csv, eval.csv, validation.csv and the TensorBoard log of a run;
- ``keep_best.py``: ``keep_best``'s snapshots, a callback of every evaluation;
- ``checkpointing.py``: saving, pruning and naming a run's resumable checkpoints;
- ``off_policy.py``: :class:`Trainer`, the off-policy loop (``rollout.learning_step`` per
  iteration);
- ``on_policy.py``: PPO's loop in the same run directory;
- ``identity.py``: a run's identity; ``run_layout.py``: the names in its directory that others
  read;
- ``state.py``: what a resumable checkpoint and a policy file hold, as types;
- ``transfer.py``: what a run takes over from an earlier one (``--init``, curriculum stages);
- ``curriculum.py``: the stages of transfer learning by task decomposition;
- ``checkpoint.py``: the file format (safetensors + a JSON manifest with checksums).
"""
