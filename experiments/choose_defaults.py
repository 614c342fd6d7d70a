"""Choose the controller's default gains by measurement on a held test set of random scenes.

The test set: every family of ``jaxposture.scenarios.families`` (clutter, corridor, crossing) with arms of
7, 10 and 12 links about 20 units long, SCENES seeded scenes each, d_s = 0.7 and Δω = 10° (the
paper's). Every combination of the candidate gains below is rolled out on all of it, batched;
success = collision-free with maximum tracking error ≤ 1e-3 of the arm's length.

    python experiments/choose_defaults.py [--scenes 48] [--steps 400]

Prints one row per candidate (success per family and overall) and the winner, and writes
runs/choose_defaults.json. docs/methods.md, "How the defaults were chosen", quotes its output.
"""

import argparse
import itertools
import json
import math
import time
from pathlib import Path

import numpy as np

from jaxposture import batch, config
from jaxposture.core import params as params_module
from jaxposture.scenarios import families as suite

CANDIDATES = {
    "null_space_gain": [0.5, 1.0, 1.5],
    "max_joint_step_deg": [1.0, 2.0, 3.0, 5.0],
    "tracking_gain": [0.5, 1.0],
}
LINKS = (7, 10, 12)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=48, help="scenes per family and arm size")
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args()
    start = time.perf_counter()
    sets = {
        (f, n): suite.make_family(f, args.scenes, num_links=n, steps=args.steps) for f in suite.FAMILIES for n in LINKS
    }
    stacked = {key: suite.stack_scenes(s) for key, s in sets.items()}
    print(f"test set: {sum(len(s) for s in sets.values())} scenes ({time.perf_counter() - start:.1f} s to generate)")
    rows = []
    names = list(CANDIDATES)
    for values in itertools.product(*CANDIDATES.values()):
        chosen = dict(zip(names, values))
        success = {}
        for (family, n), scenes in sets.items():
            scenario = scenes[0].with_controller(**chosen)
            p = config.build_params(scenario)
            summary, _ = batch.batch_rollout(stacked[(family, n)], p, scene_axes=0, params_axes=None)
            ok = (summary.first_contact_step < 0) & (
                summary.max_tracking_error <= 1e-3 * np.array([s.reach for s in scenes])
            )
            success.setdefault(family, []).append(ok)
        per_family = {f: float(np.mean(np.concatenate(v))) for f, v in success.items()}
        overall = float(np.mean(list(per_family.values())))
        rows.append({**chosen, **per_family, "overall": overall})
        print(
            " ".join(f"{k}={v:g}" for k, v in chosen.items()),
            "|",
            " ".join(f"{f} {per_family[f]:.3f}" for f in suite.FAMILIES),
            f"| overall {overall:.3f}",
            flush=True,
        )
    # Highest overall success; ties go to the candidate nearer the paper's unit gains.
    best = max(
        rows, key=lambda r: (round(r["overall"], 6), -abs(r["null_space_gain"] - 1) - abs(r["tracking_gain"] - 1))
    )
    current = {
        k: (
            math.degrees(params_module.DEFAULTS["max_joint_step"])
            if k == "max_joint_step_deg"
            else params_module.DEFAULTS[k]
        )
        for k in names
    }
    print("best:", {k: best[k] for k in names}, f"overall success {best['overall']:.3f}")
    baseline = {}
    for (family, n), scenes in sets.items():
        p = config.build_params(scenes[0].with_controller(**{k: best[k] for k in names}))
        summary, _ = batch.batch_rollout(
            stacked[(family, n)], p, scene_axes=0, params_axes=None, method="pseudoinverse"
        )
        ok = (summary.first_contact_step < 0) & (
            summary.max_tracking_error <= 1e-3 * np.array([s.reach for s in scenes])
        )
        baseline.setdefault(family, []).append(ok)
    baseline = {f: float(np.mean(np.concatenate(v))) for f, v in baseline.items()}
    print(
        "plain pseudoinverse (z = 0) with the same gains:",
        " ".join(f"{f} {v:.3f}" for f, v in baseline.items()),
        f"overall {np.mean(list(baseline.values())):.3f}",
    )
    print("package defaults:", current)
    Path("runs").mkdir(exist_ok=True)
    Path("runs/choose_defaults.json").write_text(
        json.dumps(
            {
                "scenes_per_set": args.scenes,
                "steps": args.steps,
                "links": LINKS,
                "rows": rows,
                "best": best,
                "pseudoinverse": baseline,
            },
            indent=1,
        )
    )
    print(f"wall time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
