"""The paper's method against its variants, on the held test set (docs/diagnosis.md).

    python experiments/ablate_posture.py [--scenes 48]

Seeds 0…47 of every family, arms of 7, 10 and 12 links, 400 steps (the set of
experiments/choose_defaults.py and experiments/diagnose_posture.py). Each variant is a method
value registered here, for this process only: "posture" (the paper's steps) and
"avoidance-first" (jaxposture.planar.posture.avoidance_first_velocity: the joint-step budget
goes to the escapes before the reshaping). Prints success (collision-free, tracking within 1e-3
of the arm's length) per family and overall, and the mean and 95th-percentile joint speed.
"""

import argparse

import numpy as np

import jaxposture as jp
from jaxposture import batch, scenarios
from jaxposture.planar.posture import avoidance_first_velocity
from jaxposture.scenarios import families

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--scenes", type=int, default=48, help="scenes per family and arm size (default 48)")
args = parser.parse_args()

jp.register("avoidance-first", jp.Method(planar=avoidance_first_velocity, description="escapes first in the budget"))
VARIANTS = ("posture", "avoidance-first")
sets = {
    (f, n): families.make_family(f, args.scenes, seed=0, num_links=n, steps=400)
    for f in families.FAMILIES
    for n in (7, 10, 12)
}
print("| variant | clutter | corridor | crossing | overall | mean max joint speed [rad/s] |")
print("|---|---|---|---|---|---|")
for variant in VARIANTS:
    ok = {f: [] for f in families.FAMILIES}
    speeds = []
    for (family, _links), scenes in sets.items():
        stacked = scenarios.stack_scenes(scenes)
        params = scenarios.build_params(scenes[0])  # the paper's defaults for every variant
        summary, _ = batch.batch_rollout(stacked, params, scene_axes=0, params_axes=None, method=variant)
        reach = np.array([s.reach for s in scenes])
        ok[family] += list((summary.first_contact_step < 0) & (summary.max_tracking_error <= 1e-3 * reach))
        speeds += list(summary.max_joint_speed)
    rates = [np.mean(ok[f]) for f in families.FAMILIES]
    overall = np.mean([x for f in families.FAMILIES for x in ok[f]])
    print(
        f"| {variant} | " + " | ".join(f"{r:.3f}" for r in rates) + f" | {overall:.3f} | {np.mean(speeds):.2f} |",
        flush=True,
    )
