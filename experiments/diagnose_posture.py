"""Why the paper's method fails: every posture failure on the held test set, classified.

    python experiments/diagnose_posture.py [--scenes 48]

The held test set of experiments/choose_defaults.py (seeds 0…47 of every family, arms of 7, 10
and 12 links, 400 steps; not the compare seeds, which start at 100000), each episode recorded by
jaxposture.diagnosis.record and read by diagnosis.classify. Prints the failure table of
docs/diagnosis.md, writes runs/diagnosis/failures.json and draws one scene per cause into
figures/diagnosis_<cause>.png.
"""

import argparse
import json
from collections import Counter

import jax
import numpy as np
from _common import ROOT

from jaxposture import diagnosis, plotting, scenarios
from jaxposture.episode import simulate
from jaxposture.scenarios import families

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--scenes", type=int, default=48, help="scenes per family and arm size (default 48)")
parser.add_argument(
    "--method",
    default="posture-paper",
    help="the method whose failures are read (default posture-paper, the paper's steps)",
)
args = parser.parse_args()

record = jax.jit(jax.vmap(diagnosis.record, in_axes=(0, None, None)), static_argnums=2)
failures = []
counts = {}
successes = []  # per successful episode: (fold growth over the episode, mean null-space share)
for family in families.FAMILIES:
    for n in (7, 10, 12):
        scenes = families.make_family(family, args.scenes, seed=0, num_links=n, steps=400)
        stacked = scenarios.stack_scenes(scenes)
        params = scenarios.build_params(scenes[0].with_controller(method=args.method))
        records = jax.tree.map(np.asarray, record(stacked, params, args.method))
        counts[family, n] = len(scenes)
        for i, scenario in enumerate(scenes):
            one = jax.tree.map(lambda x, i=i: x[i], records)
            velocities = np.array([p.velocity for p in scenario.obstacles])
            found = diagnosis.classify(one, velocities, scenario.reach)
            if found is not None:
                failures.append(
                    {
                        "family": family,
                        "links": n,
                        "seed": i,
                        **found,
                        "cause": diagnosis.cause(found),
                    }
                )
            else:
                growth = diagnosis.sign_changes(one.theta[-1]) - diagnosis.sign_changes(one.theta[0])
                successes.append((growth, float(np.mean(one.share))))
        print(
            f"{family}, {n} links: {sum(f['family'] == family and f['links'] == n for f in failures)} failures "
            f"of {len(scenes)}",
            flush=True,
        )

total = sum(counts.values())
print(f"\n{len(failures)} failures in {total} episodes ({args.method})\n")
print(
    "| family | episodes | failures | collision | tracking | links 1–2 first | moving obstacle | "
    "folded before | mean s before | bound binding before | cancelled escapes |"
)
print("|---|---|---|---|---|---|---|---|---|---|---|")
for family in families.FAMILIES:
    mine = [f for f in failures if f["family"] == family]
    episodes = sum(v for (fam, _), v in counts.items() if fam == family)
    collisions = [f for f in mine if f["kind"] == "collision"]
    print(
        f"| {family} | {episodes} | {len(mine)} | {len(collisions)} | {len(mine) - len(collisions)} | "
        f"{sum(f['base_link'] for f in collisions)} | {sum(f['moving'] for f in collisions)} | "
        f"{sum(f['folds_before'] > f['folds_start'] for f in collisions)} | "
        f"{np.mean([f['share_before'] for f in collisions]):.2f} | "
        f"{np.mean([f['bound_binds'] for f in collisions]):.2f} | {sum(f['cancelled'] for f in collisions)} |"
    )
causes = Counter(f["cause"] for f in failures)
print("\n| cause (the first that applies) | failures | share |")
print("|---|---|---|")
for c in diagnosis.CAUSES:
    print(f"| {c} | {causes.get(c, 0)} | {causes.get(c, 0) / max(len(failures), 1):.2f} |")
links = Counter(f["link"] for f in failures if f["link"] is not None)
print("\nfirst link to touch:", ", ".join(f"link {k}: {v}" for k, v in sorted(links.items())))
rates = [f["fold_rate"] for f in failures if f["kind"] == "collision" and f["folds_before"] > f["folds_start"]]
if rates:
    print(f"folding: sign changes grow by {np.median(rates):.2f} per 100 steps (median over the folded failures)")

folded_ok = sum(g > 0 for g, _ in successes)
print(f"successes whose arm folded too (more sign changes at step 400 than at 0): {folded_ok} of {len(successes)}")
print(
    f"mean null-space share s: {np.mean([f['share_before'] for f in failures]):.2f} in the "
    f"{diagnosis.WINDOW} steps before a failure, {np.mean([s for _, s in successes]):.2f} over successful episodes"
)

out = ROOT / "runs" / "diagnosis"
out.mkdir(parents=True, exist_ok=True)
(out / "failures.json").write_text(json.dumps(failures, indent=1) + "\n")
print(f"\nwrote {out / 'failures.json'}")
for c in diagnosis.CAUSES:
    first = next((f for f in failures if f["cause"] == c), None)
    if first is None:
        continue
    scenario = families.make_scene(first["family"], first["seed"], num_links=first["links"], steps=400)
    result = simulate(scenario.with_controller(method=args.method))
    a, m = result.arrays, result.metrics
    what = f"contact of link {first['link']} at step {first['step']}" if first["link"] else "tracking lost"
    path = ROOT / "figures" / f"diagnosis_{c.replace(' ', '_')}.png"
    plotting.plot_snapshots(
        path,
        a["joints"],
        a["obstacles"],
        a["active"],
        a["target"],
        title=f"{scenario.name}, {args.method} — {c}: {what}",
    )
    print(f"figures/{path.name}")
