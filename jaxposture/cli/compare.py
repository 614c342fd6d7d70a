"""``jaxposture compare``: every registered method on the random scene families, batched."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .. import compare, methods, scenarios
from ..scenarios import ConfigError
from ..scenarios import families as suite
from .files import write_atomically
from .progress import Bar, add_quiet


class _Losses:
    """For ``compare``'s ``keep``: of each family, the joints and verdicts of posture and of the
    winner on the scene where posture loses (:func:`jaxposture.compare.defeats`), so that its
    figures draw the table's own episodes, not a rerun (one compile per scene shape: minutes in 3-D).
    A family's runs are held until the next family begins, then reduced to that scene."""

    def __init__(self):
        self.ok, self.runs, self.kept = {}, {}, {}

    def __call__(self, family, method, ok, summary, trajectory) -> None:
        if method not in methods.METHODS:  # a method behind a safety filter: not drawn
            return
        if self.runs and family not in self.runs:
            self.finish()
        self.ok.setdefault(family, {})[method] = ok
        record = (trajectory.joints, summary.first_contact_step, summary.max_tracking_error)
        self.runs.setdefault(family, {})[method] = record

    def finish(self) -> None:
        """Keep the lost scene of the families run so far; drop the rest of their episodes."""
        for family, runs in self.runs.items():
            case = compare.defeats({family: self.ok[family]})[family] if "posture" in runs else None
            if case is not None:
                index, winner = case
                self.kept[family] = {m: tuple(np.asarray(x[index]) for x in runs[m]) for m in ("posture", winner)}
        self.runs = {}


def _defeat_figures(folder: Path, lost: dict, kept: dict, seed: int, links: int, steps: int) -> None:
    """For each family, one scene where posture loses, drawn under it and the winner."""
    from .. import plotting

    for family, case in lost.items():
        if case is None:
            continue
        index, winner = case
        scenario = suite.make_scene(family, seed + index, num_links=links, steps=steps)
        scene = scenarios.build_scene(scenario)
        moved = (
            np.arange(steps + 1)[:, None, None, None]
            * scenario.dt
            * np.asarray(scene.obstacles.velocity)[None, :, None]
        )
        obstacles = (np.asarray(scene.obstacles.vertices)[None] + moved).astype(np.float32)
        for method in ("posture", winner):
            joints, first, error = kept[family][method]
            verdict = "collision-free" if first < 0 else f"contact at step {first}"
            title = f"{scenario.name}, {method}: {verdict}, max tracking error {error:.1e}"
            plotting.plot_snapshots(
                folder / f"defeat_{family}_{method}.png",
                joints,
                obstacles,
                np.asarray(scene.obstacles.active),
                np.asarray(scene.targets),
                title=title,
                link_radius=scenario.link_radius or None,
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
    losses = _Losses()
    with Bar(None, "compare", "run", args.quiet) as bar:
        rows, success = compare.compare(
            families, args.scenes, args.links, args.steps, chosen, seed=seed, progress=bar.say, safety=safety,
            tick=bar.update_to, keep=None if args.no_figures else losses,
        )  # fmt: skip
    losses.finish()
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
        _defeat_figures(folder, lost, losses.kept, seed, args.links, args.steps)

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
