"""How the guidance fallback's defaults were chosen (docs/model.md §11): validation episodes only
(seeds 2,000,000+), conditions that are not E8's rows, every variant through the safety filter.

    python docs/results/e8/fallback_validation.py [--episodes 100] [--variants ...]

Variants: ``policy`` (pretrained:field alone), ``pursuit`` (pursuit guidance on the estimated
target speed, one agent flying 5x the episodes), ``mMARGINcCLEAR`` (the fallback with margin
MARGIN m/s and clear fraction CLEAR/100, e.g. m3c90 = the defaults, m3c0 = whenever fast).
"""

from __future__ import annotations

import argparse
import time

from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.config import TASKS, conditions, world_config
from uavtrack.evaluation import Policy, evaluate, validation_seeds
from uavtrack.fallback import FallbackConfig, GuidanceFallback
from uavtrack.policies.load import load_policy
from uavtrack.policies.saved import tested_world_fields
from uavtrack.safety import SafetyConfig, SafetyFilter

FIELD = conditions("field")
CONDITIONS = {
    "target 22 m/s": {"target_speed": 22.0},
    "target 26 m/s": {"target_speed": 26.0},
    "target 30 m/s": {"target_speed": 30.0},
    "field set": FIELD,
    "field set, target 26 m/s": {**FIELD, "target_speed": 26.0},
    "6 obstacles, target 26 m/s": {"target_speed": 26.0, "num_obstacles": 6},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100, help="per agent (default 100)")
    parser.add_argument("--variants", default="policy,pursuit,m3c0,m3c90,m2c90,m5c90")
    args = parser.parse_args()
    policy = load_policy("pretrained:field")
    base = {**TASKS["obstacles"], **tested_world_fields(policy)}
    k = policy.num_agents
    print("| condition | variant | success | tracking | collisions | guidance share |")
    print("|---|---|---|---|---|---|")
    for name, fields in CONDITIONS.items():
        cfg = world_config(**{**base, **fields})
        for variant in args.variants.split(","):
            agents = k
            flown: Policy
            if variant == "policy":
                flown = policy
            elif variant == "pursuit":
                flown, agents = PursuitGuidance(cfg, speed_from_estimate=True), 1
            else:
                margin, clear = variant[1:].split("c")
                flown = GuidanceFallback.for_policy(policy, cfg, policy.meta, FallbackConfig(
                    margin=float(margin), clear_fraction=float(clear) / 100))
            start = time.perf_counter()
            metrics = evaluate(flown, cfg, agents, validation_seeds(args.episodes * k // agents),
                               shield=SafetyFilter.for_world(cfg, SafetyConfig())).metrics
            share = metrics.get("fallback_share")
            print(f"| {name} | {variant} | {metrics['success'].mean():.3f} | "
                  f"{metrics['tracking_ratio'].mean():.3f} | {metrics['collided'].mean():.3f} | "
                  f"{'' if share is None else f'{share.mean():.3f}'} |  "
                  f"<!-- {time.perf_counter() - start:.0f} s -->", flush=True)


if __name__ == "__main__":
    main()
