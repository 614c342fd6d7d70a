"""The paper's steps against the registered "posture" in 3-D, on held spatial family scenes.

    python experiments/ablate_posture3d.py [--scenes 48]

Seeds 0…47 of clutter3d, corridor3d and crossing3d, arms of 10 links, 400 steps (not the compare
seeds); "posture-paper", "posture" (its settings and gains chosen in the plane by
experiments/ablate_posture.py) and "velocity-damper", each with its own defaults and the scenes'
d_s. Prints success (collision-free, tracking within 1e-3 of the arm's length) per family and
overall, and the mean joint speed.
"""

import argparse

import numpy as np

from jaxposture import scenarios
from jaxposture.batch import compiled_rollout
from jaxposture.scenarios import families

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--scenes", type=int, default=48, help="scenes per family (default 48)")
args = parser.parse_args()

print("| method | " + " | ".join(families.SPATIAL_FAMILIES) + " | overall | mean joint speed [rad/s] |")
print("|---|---|---|---|---|---|")
sets = {f: families.make_family(f, args.scenes, seed=0, num_links=10, steps=400) for f in families.SPATIAL_FAMILIES}
for method in ("posture-paper", "posture", "velocity-damper"):
    rates, speeds = [], []
    for scenes in sets.values():
        params = scenarios.build_params(scenes[0].with_controller(method=method))
        summary, trajectory = compiled_rollout(method, True, 0, None)(scenarios.stack_scenes(scenes), params)
        error = np.asarray(summary.max_tracking_error) / np.array([s.reach for s in scenes])
        rates.append(float(np.mean((np.asarray(summary.first_contact_step) < 0) & (error <= 1e-3))))
        speeds.append(float(np.asarray(trajectory.joint_speed).mean()))
    cells = " | ".join(f"{r:.3f}" for r in rates)
    print(f"| {method} | {cells} | {np.mean(rates):.3f} | {np.mean(speeds):.2f} |", flush=True)
