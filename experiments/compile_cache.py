"""What the command line's compilation cache saves: each command run twice in fresh processes,
first with an empty cache folder, then with what the first run left there.

    python experiments/compile_cache.py

Prints wall seconds of each run (cold, then warm), their ratio and the folder's size. The commands:
`run` on the 3-D scene, `compare` on 16 clutter3d scenes (every method, 100 steps) and `tune` on
the 3-D scene cut to 20 steps (one iteration). Every run writes into a temporary folder.
"""

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "configs" / "spatial_static.toml"


def _size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        short = tmp / "short.toml"
        short.write_text(re.sub(r"(?m)^steps = .*$", "steps = 20", SCENE.read_text(), count=1))
        commands = {
            "run configs/spatial_static.toml": ["run", str(SCENE), "--no-figures"],
            "compare --family clutter3d --scenes 16 --steps 100": [
                "compare", "--family", "clutter3d", "--scenes", "16", "--steps", "100", "--no-figures", "--quiet",
            ],
            "tune (spatial_static, 20 steps, 1 iteration)": ["tune", str(short), "--iterations", "1", "--quiet"],
        }  # fmt: skip
        print(f"{'command':52s} {'cold s':>7} {'warm s':>7} {'ratio':>6} {'cache MB':>9}")
        for name, argv in commands.items():
            cache = tmp / ("cache-" + argv[0])
            env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
            env["JAXPOSTURE_COMPILATION_CACHE"] = str(cache)
            walls = []
            for attempt in ("cold", "warm"):
                out = tmp / f"out-{argv[0]}-{attempt}"
                start = time.perf_counter()
                done = subprocess.run(
                    [sys.executable, "-m", "jaxposture.cli", *argv, "--out", str(out)],
                    env=env, capture_output=True, text=True,
                )  # fmt: skip
                walls.append(time.perf_counter() - start)
                if done.returncode != 0:
                    sys.exit(f"{name} ({attempt}) failed with exit code {done.returncode}:\n{done.stderr}")
            print(
                f"{name:52s} {walls[0]:7.1f} {walls[1]:7.1f} {walls[1] / walls[0]:6.2f} {_size(cache) / 1e6:9.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
