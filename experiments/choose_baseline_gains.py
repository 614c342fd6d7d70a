"""Choose each baseline's default d_s and Δω by measurement, as the paper method's gains were.

The same held test set as ``choose_defaults.py`` (suite seeds 0…SCENES-1 of every family), with
10-link arms; `jaxposture compare` measures on seeds from 100000 on, which neither script sees.
For every baseline, every (d_s, Δω) pair of the grid below is rolled out on every scene in one
batched program per family; the other gains stay at the package defaults. Success =
collision-free with maximum tracking error ≤ 1e-3 of the arm's length.

    python experiments/choose_baseline_gains.py [--scenes 48] [--steps 400] [--method M ...]

Prints the success of every grid point per family, and per method the best pair (ties: the one
nearer the paper's d_s = 0.7, Δω = 10°); writes runs/choose_baseline_gains.json. The winners are
what the baselines' ``Method.defaults`` (``jaxposture/methods.py``) hold.
"""

import argparse
import itertools
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxposture import batch, config
from jaxposture.scenarios import families as suite

SAFE_DISTANCES = (0.25, 0.4, 0.7, 1.0, 1.4)
ROTATION_STEPS_DEG = (1.25, 2.5, 5.0, 10.0, 20.0, 40.0)
BASELINES = ("potential-field", "maciejewski-klein", "velocity-damper")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=48, help="scenes per family")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument(
        "--method", action="append", help="methods to measure (default: the baselines; 'posture' too for reference)"
    )
    args = parser.parse_args()
    start = time.perf_counter()
    methods = args.method or [m for m in BASELINES]
    pairs = list(itertools.product(SAFE_DISTANCES, ROTATION_STEPS_DEG))
    sets = {f: suite.make_family(f, args.scenes, num_links=10, steps=args.steps) for f in suite.FAMILIES}
    results = {}
    for method in methods:
        success = np.zeros((len(pairs), len(suite.FAMILIES)))
        for j, (family, scenarios) in enumerate(sets.items()):
            stacked = suite.stack_scenes(scenarios)
            reach = np.array([s.reach for s in scenarios])
            base = config.build_params(scenarios[0].with_controller(method=method))
            grid = batch.grid(base, safe_distance=SAFE_DISTANCES, rotation_step=np.radians(ROTATION_STEPS_DEG))
            # Every (grid point, scene) pair: scenes tiled over the grid, the grid repeated per scene.
            g, s = len(pairs), len(scenarios)
            scenes = jax.tree.map(lambda x, g=g: jnp.tile(x, (g,) + (1,) * (x.ndim - 1)), stacked)
            params = jax.tree.map(lambda x, s=s: jnp.repeat(x, s, axis=0), grid)
            summary, _ = batch.batch_rollout(scenes, params, scene_axes=0, params_axes=0, method=method)
            ok = (np.asarray(summary.first_contact_step) < 0) & (
                np.asarray(summary.max_tracking_error) <= 1e-3 * np.tile(reach, g)
            )
            success[:, j] = ok.reshape(g, s).mean(axis=1)
            print(f"{method} / {family}: {g * s} episodes, {time.perf_counter() - start:.0f} s so far", flush=True)
        overall = success.mean(axis=1)
        for (d, w), row, o in zip(pairs, success, overall):
            print(
                f"  {method:18s} d_s={d:<4g} Δω={w:<4g}° | "
                + " ".join(f"{f} {v:.3f}" for f, v in zip(suite.FAMILIES, row))
                + f" | overall {o:.3f}"
            )
        best = max(
            range(len(pairs)),
            key=lambda i: (round(overall[i], 6), -abs(pairs[i][0] - 0.7) - abs(math.log(pairs[i][1] / 10))),
        )
        results[method] = {
            "grid": [
                {"safe_distance": d, "rotation_step_deg": w, **dict(zip(suite.FAMILIES, row)), "overall": o}
                for (d, w), row, o in zip(pairs, success.tolist(), overall.tolist())
            ],
            "best": {
                "safe_distance": pairs[best][0],
                "rotation_step_deg": pairs[best][1],
                "overall": float(overall[best]),
            },
        }
        print(
            f"best for {method}: d_s = {pairs[best][0]:g}, Δω = {pairs[best][1]:g}°, "
            f"overall success {overall[best]:.3f}",
            flush=True,
        )
    Path("runs").mkdir(exist_ok=True)
    out = Path("runs/choose_baseline_gains.json")  # methods measured earlier are kept
    previous = json.loads(out.read_text())["methods"] if out.exists() else {}
    out.write_text(
        json.dumps({"scenes": args.scenes, "steps": args.steps, "methods": {**previous, **results}}, indent=1)
    )
    print(f"wall time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
