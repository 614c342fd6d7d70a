"""``jaxposture compare``: every registered method on the random scene families, batched."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .. import compare, episode, methods, scenarios
from ..scenarios import ConfigError
from ..scenarios import families as suite
from .files import write_atomically
from .progress import Bar, add_quiet


class _Losses:
    """For ``compare``'s ``keep``: of each family, the scene where posture loses and its winner
    (:func:`jaxposture.compare.defeats`, in ``lost``) and, with ``draw``, the joints and verdicts of
    both there, so that the figures draw the table's own episodes, not a rerun (one compile per scene
    shape: minutes in 3-D). A family's runs are held until the next family begins."""

    def __init__(self, draw: bool = True):
        self.draw, self.ok, self.runs, self.lost, self.kept = draw, {}, {}, {}, {}

    def __call__(self, family, method, ok, summary, trajectory) -> None:
        if method not in methods.METHODS:  # a method behind a safety filter: not drawn
            return
        if self.ok and family not in self.ok:
            self.finish()
        self.ok.setdefault(family, {})[method] = ok
        if self.draw:
            record = (trajectory.joints, summary.first_contact_step, summary.max_tracking_error)
            self.runs.setdefault(family, {})[method] = record

    def finish(self) -> None:
        """Find the lost scene of the families run so far; keep only its episodes."""
        for family, by_method in self.ok.items():
            if "posture" not in by_method:
                continue
            case = self.lost[family] = compare.defeats({family: by_method})[family]
            if case is not None and self.draw:
                index, winner = case
                runs = self.runs[family]
                self.kept[family] = {m: tuple(np.asarray(x[index]) for x in runs[m]) for m in ("posture", winner)}
        self.ok, self.runs = {}, {}


def _defeat_figures(folder: Path, lost: dict, kept: dict, seed: int, links: int, steps: int) -> None:
    """For each family, one scene where posture loses, drawn under it and the winner."""
    from .. import plotting

    for family, case in lost.items():
        if case is None:
            continue
        index, winner = case
        scenario = suite.make_scene(family, seed + index, num_links=links, steps=steps)
        scene = scenarios.build_scene(scenario)
        obstacles = episode.obstacles_over(scene, steps, scenario.dt)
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
    losses = _Losses(draw=not args.no_figures)
    with Bar(None, "compare", "run", args.quiet) as bar:
        rows, _ = compare.compare(
            families, args.scenes, args.links, args.steps, chosen, seed=seed, progress=bar.say, safety=safety,
            tick=bar.update_to, keep=losses,
        )  # fmt: skip
    losses.finish()
    table = compare.markdown(rows)
    out = Path(args.out) if args.out else Path("runs") / "compare"
    lost = losses.lost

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
