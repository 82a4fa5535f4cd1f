"""``uavtrack export``: one agent's actor for onboard use (safetensors + card, or ONNX), with
the safety filter's parameters in the card on request."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from uavtrack.cli.common import (
    FALLBACK_HELP,
    _config_file,
    _fallback,
    _policy_source,
    _policy_world,
    _shield,
    read_overrides,
)
from uavtrack.config import TASKS
from uavtrack.errors import UsageError

if TYPE_CHECKING:
    from uavtrack.cli.common import Subparsers


def add_arguments(sub: Subparsers) -> None:
    """The ``uavtrack export`` parser and its options, added to ``sub``."""
    tasks = sorted(TASKS)
    p = sub.add_parser("export", help="write one agent's actor for onboard use (NumPy or ONNX)")
    p.add_argument("checkpoint", type=_policy_source,
                   help="a run directory, its policy.json, or pretrained:NAME")
    p.add_argument("--agent", type=int, default=0, help="agent index (default: %(default)s)")
    p.add_argument("--out", type=Path, default=Path("actor"),
                   help="output stem: writes STEM.safetensors (or STEM.onnx) and STEM.json "
                        "(default: actor)")
    p.add_argument("--format", choices=("safetensors", "onnx"), default="safetensors",
                   help="safetensors: nn.Sequential state dict for NumpyActor or torch; onnx: "
                        "an ONNX model for onnxruntime, needs the onnx extra "
                        "(default: %(default)s)")
    p.add_argument("--shield", action="store_true",
                   help="put the safety filter's parameters (for the policy's test world, the "
                        "[safety] table of --config) into the card: "
                        "uavtrack.onboard.ShieldedActor flies the actor through it")
    p.add_argument("--fallback", action="store_true",
                   help="put the guidance fallback's parameters into the card (with --shield, "
                        "ShieldedActor flies actor -> fallback -> filter): "
                        + FALLBACK_HELP.split(" (")[0])
    p.add_argument("--config", type=_config_file, default=None,
                   help="TOML file whose [world] table changes the world the filter is built "
                        "for and whose [safety] and [fallback] tables set their parameters")
    p.add_argument("--task", choices=tasks, default=None,
                   help="task of the filter's world (default: the policy's)")


def run(args: argparse.Namespace) -> int:
    """Run ``uavtrack export``; the exit code (errors are raised, as ``main`` handles them)."""
    from uavtrack.fallback import GuidanceFallback
    from uavtrack.policies.export import export_actor
    from uavtrack.policies.load import load_policy

    policy = load_policy(args.checkpoint)
    if not 0 <= args.agent < policy.num_agents:
        raise UsageError(f"--agent must be in 0..{policy.num_agents - 1} ({policy.path} holds "
                         f"{policy.num_agents} agents), got {args.agent}")
    shield = fallback = None
    if args.shield or args.fallback or args.config:
        cfg = _policy_world(policy, args.task, read_overrides(args.config).get("world", {}),
                            args.config)
        shield = _shield(args, cfg, policy)
        monitored = _fallback(args, cfg, policy)
        fallback = monitored if isinstance(monitored, GuidanceFallback) else None
    card = export_actor(policy, args.agent, args.out, format=args.format, shield=shield,
                        fallback=fallback)
    if args.format == "onnx":
        model = card.with_suffix(".onnx")
        print(f"wrote {model} and its card {card}; run it with "
              f"onnxruntime.InferenceSession({str(model)!r}) (input 'obs', output 'action')")
    else:
        runner = (f"uavtrack.onboard.ShieldedActor.load({str(card)!r})" if shield else
                  f"uavtrack.onboard.NumpyActor.load({str(card)!r})" if fallback is None else
                  "uavtrack.fallback.GuidanceFallback.from_card(actor, actor.card) with actor = "
                  f"uavtrack.onboard.NumpyActor.load({str(card)!r})")
        print(f"wrote {card} and its weights; run them with {runner}")
    return 0
