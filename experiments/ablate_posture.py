"""The paper's steps against the posture options, alone and together, on the held test set.

    python experiments/ablate_posture.py [--scenes 48]

Seeds 0…47 of every family, arms of 7, 10 and 12 links, 400 steps (the set of
experiments/choose_defaults.py and experiments/diagnose_posture.py; not the compare seeds).
Every row is the posture method with jaxposture.core.posture_settings.PostureSettings and gains
(d_s stays the scenes' 0.7; the joint-step bound 2°): first the paper ("posture-paper"), each option alone and
"avoidance-first" (jaxposture.planar.posture.avoidance_first_velocity, registered here); then the
grid over every combination; its best row with distance_exponent 0 (see below) is what
jaxposture.methods registers as "posture". Prints success (collision-free, tracking within 1e-3 of
the arm's length) per family and overall, the median of the per-episode maximum tracking error
over the arm's length, and the mean joint speed (fastest joint, over steps and episodes).
"""

import argparse
import itertools
import math
import time

import numpy as np

import jaxposture as jp
from jaxposture import scenarios
from jaxposture.batch import compiled_rollout
from jaxposture.core.posture_settings import PostureSettings
from jaxposture.core.pytree import replace
from jaxposture.planar.posture import avoidance_first_velocity
from jaxposture.scenarios import families

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--scenes", type=int, default=48, help="scenes per family and arm size (default 48)")
args = parser.parse_args()

jp.register("avoidance-first", jp.Method(planar=avoidance_first_velocity, description="escapes first in the budget"))
sets = {
    (f, n): families.make_family(f, args.scenes, seed=0, num_links=n, steps=400)
    for f in families.FAMILIES
    for n in (7, 10, 12)
}
stacked = {key: scenarios.stack_scenes(scenes) for key, scenes in sets.items()}
base_params = {
    key: scenarios.build_params(scenes[0].with_controller(method="posture-paper")) for key, scenes in sets.items()
}


def measure(method="posture-paper", settings=None, rotation_deg=10.0, gain=1.5):
    """Success per family and overall, median max tracking error / reach, mean joint speed."""
    ok = {f: [] for f in families.FAMILIES}
    errors, speeds = [], []
    for (family, _links), scenes in sets.items():
        params = replace(
            base_params[family, _links],
            rotation_step=np.float32(math.radians(rotation_deg)),
            null_space_gain=np.float32(gain),
            settings=settings,
        )
        summary, trajectory = compiled_rollout(method, True, 0, None)(stacked[family, _links], params)
        reach = np.array([s.reach for s in scenes])
        error = np.asarray(summary.max_tracking_error) / reach
        ok[family] += list((np.asarray(summary.first_contact_step) < 0) & (error <= 1e-3))
        errors += list(error)
        speeds.append(np.asarray(trajectory.joint_speed).mean())
    rates = [float(np.mean(ok[f])) for f in families.FAMILIES]
    return rates, float(np.mean(sum(ok.values(), []))), float(np.median(errors)), float(np.mean(speeds))


def row(label, result):
    rates, overall, error, speed = result
    cells = " | ".join(f"{r:.3f}" for r in rates)
    print(f"| {label} | {cells} | {overall:.3f} | {error:.1e} | {speed:.2f} |", flush=True)


def settings(a=0.0, p=0.0, c=0.0, m=1):
    f = np.float32
    return PostureSettings(follow=f(a), distance_exponent=f(p), joint_clip=f(c), substeps=m)


start = time.perf_counter()
header = "| clutter | corridor | crossing | overall | median max error / length | mean joint speed [rad/s] |"
print("Each option alone (shared gains: null-space gain 1.5, Δω 10°, joint step 2°):\n")
print("| variant " + header)
print("|---|---|---|---|---|---|---|")
row("posture-paper (the paper's steps)", measure())
row("links turned to follow, α = 0.5", measure("posture", settings(a=0.5)))
row("links turned to follow, α = 1", measure("posture", settings(a=1.0)))
row("Δω by distance, p = 1", measure("posture", settings(p=1.0)))
row("z saturated per joint, c = 1", measure("posture", settings(c=1.0)))
row("2 sub-steps of the backward pass", measure("posture", settings(m=2)))
row("avoidance first in the budget", measure("avoidance-first"))

# Gains: the shared defaults (Δω 10°, null-space gain 1.5) or gentler ones (5°, 1.25).
grid = [
    (*o, *g)
    for o in itertools.product((0.0, 0.5, 1.0), (0.0, 1.0), (0.0, 4.0), (1, 2))
    for g in ((10.0, 1.5), (5.0, 1.25))
]
results = []
for a, p, c, m, rotation, gain in grid:
    results.append(((a, p, c, m, rotation, gain), measure("posture", settings(a, p, c, m), rotation, gain)))
results.sort(key=lambda item: (-item[1][1], item[1][3]))
print(f"\nThe grid, {len(grid)} combinations; the ten best overall (ties: slower joints first):\n")
print("| α | p | c | sub-steps | Δω [°] | null-space gain " + header)
print("|---|---|---|---|---|---|---|---|---|---|---|---|")
for (a, p, c, m, rotation, gain), result in results[:10]:
    row(f"{a:g} | {p:g} | {c:g} | {m} | {rotation:g} | {gain:g}", result)
(a, p, c, m, rotation, gain), best = results[0]
print(
    f"\nbest: follow={a:g}, distance_exponent={p:g}, joint_clip={c:g}, substeps={m}, rotation_step={rotation:g}°, "
    f"null_space_gain={gain:g} ({time.perf_counter() - start:.0f} s)"
)
print("\nWhere the joint speed comes from: the same episodes with every obstacle inactive (nothing to avoid):\n")
print("| method | mean joint speed [rad/s] |")
print("|---|---|")
stacked = {
    key: replace(s, obstacles=replace(s.obstacles, active=s.obstacles.active & False)) for key, s in stacked.items()
}
for name in ("posture-paper", "posture", "pseudoinverse", "velocity-damper"):
    own = scenarios.build_params(sets["clutter", 7][0].with_controller(method=name))
    base_params = {key: replace(p, settings=own.settings) for key, p in base_params.items()}
    gains = jp.methods.defaults_for(name)
    speed = measure(name, own.settings, math.degrees(gains["rotation_step"]), gains["null_space_gain"])[3]
    print(f"| {name} | {speed:.2f} |", flush=True)
# The registered choice: the best row with p = 0 (p > 0 multiplies the escape of a link inside an
# obstacle by up to 20, past half a turn, and the link of tests/test_recovery.py stays inside);
# ties go to fewer passes, then no clip, then slower joints.
chosen = min((r for r in results if r[0][1] == 0.0), key=lambda r: (-r[1][1], r[0][3], r[0][2], r[1][3]))
a, p, c, m, rotation, gain = chosen[0]
print(
    f"chosen (p = 0): follow={a:g}, joint_clip={c:g}, substeps={m}, "
    f"rotation_step={rotation:g}°, null_space_gain={gain:g}"
)
registered = jp.methods.get("posture")
print(f"registered as posture: {registered.settings}, {registered.defaults}")
