"""``jaxposture compare``: every registered method on the random scene families, batched."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .. import compare, methods
from ..episode import simulate
from ..scenarios import ConfigError
from ..scenarios import families as suite
from .files import write_atomically
from .progress import Bar, add_quiet


def _defeat_figures(folder: Path, lost: dict, seed: int, links: int, steps: int) -> None:
    """For each family, one scene where posture loses, drawn under it and the winner."""
    from .. import plotting

    for family, case in lost.items():
        if case is None:
            continue
        index, winner = case
        scenario = suite.make_scene(family, seed + index, num_links=links, steps=steps)
        for method in ("posture", winner):
            result = simulate(scenario.with_controller(method=method))
            m, a = result.metrics, result.arrays
            verdict = "collision-free" if m["collision_free"] else f"contact at step {m['first_contact_step']}"
            title = f"{scenario.name}, {method}: {verdict}, max tracking error {m['max_tracking_error']:.1e}"
            plotting.plot_snapshots(
                folder / f"defeat_{family}_{method}.png",
                a["joints"],
                a["obstacles"],
                a["active"],
                a["target"],
                title=title,
                link_radius=m["link_radius"] or None,
            )


def command(args: argparse.Namespace) -> int:
    families = tuple(args.family) if args.family else suite.families(args.dimension)
    for f in families:
        if f not in suite.ALL_FAMILIES:
            raise ConfigError(f"--family: unknown family {f!r} (valid: {', '.join(suite.ALL_FAMILIES)})")
    seed = compare.SEED if args.seed is None else args.seed
    chosen = tuple(args.method) if args.method else None
    for m in chosen or ():
        if m not in methods.METHODS:
            raise ConfigError(f"--method: unknown method {m!r} (valid: {', '.join(methods.names())})")
    if args.scenes < 1 or args.steps < 1 or args.links < 3:
        raise ConfigError("--scenes and --steps must be ≥ 1 and --links ≥ 3")
    safety = ("none", *dict.fromkeys(f for f in args.safety or () if f != "none"))
    with Bar(None, "compare", "run", args.quiet) as bar:
        rows, success = compare.compare(
            families, args.scenes, args.links, args.steps, chosen, seed=seed, progress=bar.say, safety=safety,
            tick=bar.update_to,
        )  # fmt: skip
    table = compare.markdown(rows)
    out = Path(args.out) if args.out else Path("runs") / "compare"
    plain = {family: {m: ok for m, ok in by.items() if m in methods.METHODS} for family, by in success.items()}
    lost = compare.defeats(plain) if all("posture" in by for by in plain.values()) else {}

    def write(folder: Path) -> None:
        (folder / "compare.md").write_text(table)
        (folder / "compare.json").write_text(json.dumps({"rows": rows, "posture_defeated": lost}, indent=1) + "\n")
        if args.no_figures:
            return
        from .. import plotting

        plotting.plot_compare(
            folder / "compare.png",
            rows,
            title=f"{args.scenes} held-out scenes per family, {args.links} links, "
            f"{args.steps} steps: success and clearance by method",
        )
        _defeat_figures(folder, lost, seed, args.links, args.steps)

    write_atomically(out, write)
    print(table, end="")
    for family, case in lost.items():
        if case is not None:
            print(f"{family}: posture fails on {family}-{args.links}-{seed + case[0]}, where {case[1]} succeeds")
    print(f"wrote {out}/")
    return 0


def add_parser(sub) -> None:
    co = sub.add_parser(
        "compare",
        help="every null-space method on random scene families, batched",
        description="Run every registered method (or those given with --method) on seeded random scenes, each "
        "family batched into one program, and print success, clearance, tracking and speed per method.",
    )
    co.add_argument(
        "--family",
        action="append",
        help="clutter, corridor, crossing, or the 3-D clutter3d, corridor3d, crossing3d "
        "(repeatable; default: every family of --dimension)",
    )
    co.add_argument(
        "--dimension",
        type=int,
        choices=(2, 3),
        default=2,
        help="without --family: the planar families (2, default) or the 3-D ones (3)",
    )
    co.add_argument("--scenes", type=int, default=100, help="scenes per family (default 100)")
    co.add_argument("--links", type=int, default=10, help="links per arm (default 10)")
    co.add_argument("--steps", type=int, default=400, help="control steps per scene (default 400)")
    co.add_argument("--method", action="append", help="a registered method (repeatable; default: every method)")
    co.add_argument(
        "--safety",
        action="append",
        choices=("none", "damper"),
        help="also run every method behind this safety filter, in rows of their own (e.g. posture+damper)",
    )
    co.add_argument("--seed", type=int, default=None, help="first scene seed (default: the held-out range, 100000)")
    co.add_argument("--out", help="output folder (default: runs/compare)")
    co.add_argument("--no-figures", action="store_true", help="write only compare.md and compare.json")
    add_quiet(co)
    co.set_defaults(func=command)
