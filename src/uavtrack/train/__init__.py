"""Training: one run of K agents, what it saves, and the curriculum of runs (docs/model.md §4).

- ``settings.py``: :class:`TrainSettings`, how long a run trains and which policy it delivers;
- ``trainer.py``: the loop (``rollout.learning_step`` per iteration), metrics, evaluation,
  checkpoints;
- ``state.py``: what a resumable checkpoint and a policy file hold, as types;
- ``transfer.py``: what a run takes over from an earlier one (``--init``, curriculum stages);
- ``curriculum.py``: the stages of transfer learning by task decomposition;
- ``checkpoint.py``: the file format (safetensors + a JSON manifest with checksums).
"""
