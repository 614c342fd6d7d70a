"""The package's own jits (jaxposture/compiling.py): what they pass to XLA, and when."""

import os
import re
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxposture import cli
from jaxposture.core import compiling
from jaxposture.planar import geometry

DEFAULT = {"xla_cpu_use_fusion_emitters": True}  # XLA's own default, whatever XLA_FLAGS says


def _distances(p0, p1, vertices):
    return jax.vmap(geometry.signed_distance)(p0, p1, vertices)


def _pairs():
    rng = np.random.default_rng(0)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    p0 = rng.uniform(-1, 2, (64, 2))
    return jnp.asarray(p0), jnp.asarray(p0 + rng.normal(size=(64, 2))), jnp.asarray(np.broadcast_to(square, (64, 4, 2)))


def test_the_package_jits_agree_with_xla_defaults():
    """Values only: in the suite XLA_FLAGS already asks for the elemental emitters, so whether
    compiling.jit passes the option is checked in a fresh process (below)."""
    options = compiling.compiler_options()
    assert options in (None, {"xla_cpu_use_fusion_emitters": False})
    if compiling.use_default_emitters():
        assert options is None
    if options is not None:
        options["xla_cpu_use_fusion_emitters"] = True
        assert compiling.compiler_options() == {"xla_cpu_use_fusion_emitters": False}  # a copy each time
    if options is None and not compiling.use_default_emitters():
        pytest.skip("this XLA does not know xla_cpu_use_fusion_emitters")
    ours = compiling.jit(_distances).lower(*_pairs()).compile()
    theirs = jax.jit(_distances, compiler_options=DEFAULT).lower(*_pairs()).compile()
    np.testing.assert_allclose(ours(*_pairs()), theirs(*_pairs()), rtol=0, atol=1e-14)  # float64


def test_a_bad_setting_is_one_line_naming_it(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv(compiling.ENV, "fast")
    with pytest.raises(ValueError, match=r"^JAXPOSTURE_XLA_EMITTERS must be 'elemental' or 'default', got 'fast'$"):
        compiling.use_default_emitters()
    assert cli.main(["run", "--out", str(tmp_path / "out"), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "JAXPOSTURE_XLA_EMITTERS" in err
    assert not (tmp_path / "out").exists()  # refused before any work


FRESH = r"""
import jaxposture, jaxposture.batch, jaxposture.tune, jaxposture.episode, jaxposture.cli, jaxposture.scenarios.families
from jax._src import xla_bridge
assert not xla_bridge.backends_are_initialized(), "importing the package started JAX's backend"
import jax, jax.numpy as jnp
from jaxposture.core import compiling
def reduction(x):  # a reduction that the two emitters fuse differently
    return jnp.sum(jnp.sin(x) * jnp.cos(x[::-1]))
x = jnp.ones(64)
text = lambda f: f.lower(x).compile().as_text()
ours = text(compiling.jit(reduction))
if compiling.compiler_options() is None:
    print("this XLA does not know the option")
else:
    assert compiling.compiler_options() == {"xla_cpu_use_fusion_emitters": False}
    assert ours == text(jax.jit(reduction, compiler_options=compiling.compiler_options()))
    assert ours != text(jax.jit(reduction)), "the option did not reach XLA"
"""


def test_in_a_fresh_process_the_package_jits_pass_the_option_and_start_nothing_at_import():
    """Without the suite's XLA flag: jax.distributed.initialize must run before JAX's backend
    starts, so importing the package must not start it; then compiling.jit compiles with the
    option, which plain jax.jit does not."""
    flags = os.environ.get("XLA_FLAGS", "").replace(compiling.XLA_FLAG, "").strip()
    env = {k: v for k, v in os.environ.items() if k != compiling.ENV} | {"XLA_FLAGS": flags}
    out = subprocess.run([sys.executable, "-c", FRESH], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    if "does not know" in out.stdout:
        pytest.skip("this XLA does not know xla_cpu_use_fusion_emitters")


def test_the_options_apply_per_backend(monkeypatch):
    """The CPU emitter option goes only to CPU compiles: a GPU (or TPU) keeps XLA's defaults."""
    from jaxposture.core import compiling

    monkeypatch.delenv(compiling.ENV, raising=False)
    compiling._known.cache_clear()
    try:
        assert compiling.compiler_options() == {"xla_cpu_use_fusion_emitters": False}  # this machine: CPU
        monkeypatch.setattr(compiling.jax, "default_backend", lambda: "gpu")
        assert compiling.compiler_options() is None
    finally:
        compiling._known.cache_clear()  # the suite's own setting is read again


WIDE = r"""
import os, sys
from jaxposture.core import compiling
print(compiling.vectorize_wide_kernels(), os.environ.get("XLA_FLAGS", ""))
if len(sys.argv) > 1:
    os.environ["XLA_FLAGS"] += f" --xla_dump_to={sys.argv[1]}"
    import jax, jax.numpy as jnp
    def wide(x):  # one kernel reading 256 rows of x, as the unrolled distance kernels read features
        acc = jnp.zeros(x.shape[1:])
        for i in range(x.shape[0]):
            acc = jnp.where(x[i] < acc, x[i] * x[(7 * i + 3) % x.shape[0]], acc - x[i])
        return acc
    jax.jit(wide).lower(jnp.ones((256, 4096), jnp.float32)).compile()
"""


def _fresh(*args, **env):
    flags = os.environ.get("XLA_FLAGS", "").replace(compiling.LLVM_FLAG, "").strip()
    env = {k: v for k, v in os.environ.items() if k != compiling.ENV} | {"XLA_FLAGS": flags, **env}
    out = subprocess.run([sys.executable, "-c", WIDE, *args], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def test_wide_kernels_are_vectorised_where_asked_and_yours_are_kept(tmp_path):
    """vectorize_wide_kernels sets XLA_FLAGS, and with it LLVM vectorises a kernel reading 256
    arrays (its optimised IR has vector arithmetic); it leaves your own LLVM options and
    JAXPOSTURE_XLA_EMITTERS=default alone."""
    out = _fresh(str(tmp_path))
    assert out.startswith("True") and compiling.LLVM_FLAG in out
    ir = [p.read_text() for p in tmp_path.glob("*wide*ir-with-opt.ll")]
    assert ir, sorted(p.name for p in tmp_path.iterdir())[:20]
    assert any(re.search(r"<(4|8|16) x float>", text) for text in ir), "the wide kernel was not vectorised"
    mine = "--xla_backend_extra_options=-vectorize-memory-check-threshold=64"
    assert _fresh(XLA_FLAGS=mine).strip() == f"False {mine}"
    assert _fresh(**{compiling.ENV: "default"}).startswith("False")


CACHED = r"""
import json, os, sys
import jax, jax.numpy as jnp
from jaxposture import cli
from jaxposture.core import compiling
events = []
jax.monitoring.register_event_listener(lambda event, **_: events.append(event))
cli._settings(sys.argv[1])
cli._start_jax()
x = compiling.jit(lambda x: jnp.sin(x) * 2.0 + jnp.cos(x))(jnp.ones(7))
folder = jax.config.jax_compilation_cache_dir if jax.config.jax_enable_compilation_cache else None
hits = events.count("/jax/compilation_cache/cache_hits")
print(json.dumps({"folder": folder, "hits": hits, "x": float(x[0])}))
"""


def test_the_command_line_keeps_what_it_compiles_where_asked_and_loads_it_next_time(tmp_path):
    """JAX's persistent cache: in a subfolder per host CPU of the folder asked for (a second
    process loads the program), in the user's own folder where JAX has one, nowhere unasked or
    for bench; a folder that cannot be made refused in one line. Fresh processes: the cache is set
    before the first compile."""
    home = tmp_path / "home"
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", compiling.CACHE_ENV)}
    env.update(JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"))

    def run(command="run", **extra):
        out = subprocess.run(
            [sys.executable, "-c", CACHED, command], env={**env, **extra}, capture_output=True, text=True, timeout=300
        )
        assert out.returncode == 0, out.stderr
        return __import__("json").loads(out.stdout.strip().splitlines()[-1])

    asked = tmp_path / "asked"
    first, second = run(JAXPOSTURE_COMPILATION_CACHE=str(asked)), run(JAXPOSTURE_COMPILATION_CACHE=str(asked))
    (host,) = os.listdir(asked)
    assert host.startswith("host-") and first["folder"] == str(asked / host) and first["hits"] == 0
    assert os.listdir(asked / host) and second["hits"] >= 1 and second["x"] == first["x"]
    mine = tmp_path / "mine"
    assert run(JAXPOSTURE_COMPILATION_CACHE=str(asked), JAX_COMPILATION_CACHE_DIR=str(mine))["folder"] == str(mine)
    assert os.listdir(mine)
    theirs = tmp_path / "theirs"
    assert (
        run("bench", JAXPOSTURE_COMPILATION_CACHE=str(asked), JAX_COMPILATION_CACHE_DIR=str(theirs))["folder"] is None
    )
    assert not theirs.exists() or not os.listdir(theirs)  # bench compiles afresh, even with a cache of yours
    assert run()["folder"] is None and not home.exists()  # unasked: nothing kept, nothing written
    assert run(JAXPOSTURE_COMPILATION_CACHE="~/xla")["folder"].startswith(str(home / "xla" / "host-"))
    (tmp_path / "a-file").write_text("")  # a folder that cannot be made: one line, no work done
    out = subprocess.run(
        [sys.executable, "-m", "jaxposture.cli", "run", "--no-figures", "--out", str(tmp_path / "run")],
        env={**env, compiling.CACHE_ENV: str(tmp_path / "a-file" / "xla")},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    assert compiling.CACHE_ENV in out.stderr and "a-file" in out.stderr
    assert not (tmp_path / "run").exists()
