"""LearnerConfig.thin_matmul="numpy" (networks.py): the thin products through NumPy's matmul.

Opt-in, since its rounding differs from the default torch.bmm: it must agree with the default to
float32 accuracy, keep the batching guarantee (an agent in a group computes bit for bit what it
computes alone) and leave the default path untouched.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from _loop import _train

from uavtrack.agents import ALL_PARTS, LearnerConfig, agent_state
from uavtrack.agents.learners import make_learner
from uavtrack.agents.networks import EnsembleMLP
from uavtrack.errors import ConfigError

OBS, ACT = 12, 2


def _cfg(algo, **kw):
    return LearnerConfig(**{"algo": algo, "batch_size": 64, "buffer_size": 3000,
                            "learning_starts": 64, **kw})


def test_thin_products_agree_with_torch_and_backward():
    gens = [torch.Generator().manual_seed(s) for s in (1, 2, 3)]
    ref = EnsembleMLP.init((14, 64, 64, 1), gens, copies=2)
    fast = EnsembleMLP(ref.sizes, 3, copies=2, flat=ref.flat.clone(), thin_matmul="numpy")
    x = torch.randn(3, 32, 14)
    (out_r, in_r), (out_f, in_f) = ref.forward_keep(x), fast.forward_keep(x)
    torch.testing.assert_close(out_f, out_r)
    g = torch.randn_like(out_r)
    (w_r, d_r), (w_f, d_f) = (net.backward(i, o, g, input_cols=slice(12, None))
                              for net, i, o in ((ref, in_r, out_r), (fast, in_f, out_f)))
    torch.testing.assert_close(w_f, w_r)
    torch.testing.assert_close(d_f, d_r)


@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_numpy_thin_matmul_keeps_batching_guarantee(algo):
    steps = 250
    cfg = _cfg(algo, thin_matmul="numpy")
    batch = make_learner(OBS, ACT, cfg, [10, 11, 12])
    _train(batch, steps, np.array([steps] * 3))
    alone = make_learner(OBS, ACT, cfg, [11])
    _train(alone, steps, np.array([steps]))
    got, ref = agent_state(batch, 1, ALL_PARTS), alone.state_dict(ALL_PARTS)
    for name in ref:
        assert torch.equal(got[name], ref[name]), name
    # ... and it trains what the default trains, up to float32 rounding along the way
    default = make_learner(OBS, ACT, _cfg(algo), [11])
    _train(default, steps, np.array([steps]))
    for name, v in default.state_dict(ALL_PARTS).items():
        if name.startswith("actor.") or name.startswith("critic."):
            torch.testing.assert_close(ref[name], v, atol=1e-3, rtol=1e-2)


def test_thin_matmul_checked():
    with pytest.raises(ConfigError, match="thin_matmul"):
        LearnerConfig(thin_matmul="fast")
    with pytest.raises(ConfigError, match="thin_matmul"):
        make_learner(OBS, ACT, [_cfg("ddpg"), _cfg("ddpg", thin_matmul="numpy")], [1, 2])
    with pytest.raises(ValueError, match="thin_matmul"):
        EnsembleMLP((4, 2), 1, thin_matmul="blas")
