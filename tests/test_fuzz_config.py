"""Fuzzing the loader: mutated scenario files and dicts are either a Scenario or a ConfigError.

Any other exception (IndexError, OverflowError, TypeError, ...) is a loader bug: it would reach
the command line as a traceback. A refusal's message must be non-empty and one line; an
accepted scenario must satisfy what the checks promise.
"""

import copy
import math
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
import tomllib
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxposture as jp
from jaxposture import config

SCENES = Path(jp.__file__).parent / "scenes"
TEXTS = {path.stem: path.read_text() for path in sorted(SCENES.glob("*.toml"))}
assert set(TEXTS) >= {"fig5_static", "fig6_dynamic"}
FUZZ = settings(deadline=None, max_examples=100, suppress_health_check=[HealthCheck.too_slow])

# Replacements for a number in the text, or for a value in the dict.
TEXT_VALUES = [
    '"x"',
    '"1.0"',
    "-1",
    "-0.0",
    "0",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-320",
    "1e400",
    "9" * 30,
    "-" + "9" * 400,
    "true",
    "[]",
    "[1.0]",
    "[[1.0, 2.0]]",
    "{}",
    "{ a = 1 }",
    "1979-05-27",
    "0x10",
]
DICT_VALUES = [
    None,
    "x",
    "posture",
    "",
    -1,
    0,
    1,
    -0.5,
    0.5,
    2**63,
    10**400,
    -(10**400),
    math.nan,
    math.inf,
    -math.inf,
    1e308,
    -1e308,
    5e-324,
    True,
    False,
    [],
    {},
    [1.0],
    [1.0, 2.0],
    [1.0, 2.0, 3.0],
    [[1.0, 2.0]] * 3,
    [[0.0, 0.0], [1.0, 0.0]],
    {"vertices": []},
    {"a": 1},
    ["a", "b"],
    [None],
    (1.0, 2.0),
]
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
INNER_LIST = re.compile(r"\[[^\[\]]*\]")


def check_outcome(outcome):
    """outcome: a Scenario or the ConfigError raised; anything else has already failed the test."""
    if isinstance(outcome, config.ConfigError):
        message = str(outcome)
        assert message.strip(), "empty ConfigError message"
        assert len(message.splitlines()) == 1, f"not one line: {message!r}"
        return
    assert isinstance(outcome, config.Scenario)
    s = outcome
    n = s.lengths.size
    assert n >= 3 and np.all(s.lengths > 0) and np.isfinite(s.reach)
    dim = getattr(s, "dimension", 2)  # 3 for a SpatialScenario (the built-in spatial scenes are fuzzed too)
    assert s.initial_angles.shape == ((n,) if dim == 2 else (n, 2)) and np.all(np.isfinite(s.initial_angles))
    assert s.base.shape == (dim,) and np.all(np.isfinite(s.base))
    assert s.link_radius >= 0 and s.dt > 0 and math.isfinite(s.dt)
    assert isinstance(s.steps, int) and s.steps >= 1
    assert s.waypoints.ndim == 2 and s.waypoints.shape[1] == dim and len(s.waypoints) >= 1
    assert np.all(np.linalg.norm(s.waypoints - s.base, axis=1) <= s.reach)
    own = jp.METHODS[s.controller["method"]].setting_names()  # a method's own settings are keys too
    assert set(s.controller) == set(config.SCHEMA["controller"]) | set(own)
    assert all(math.isfinite(v) for k, v in s.controller.items() if k not in ("method", "safety"))
    assert s.controller["safety"] in ("none", "damper")
    assert s.controller["safe_distance"] > 0
    for p in s.obstacles:
        assert p.vertices.ndim == 2 and p.vertices.shape[0] >= dim + 1 and p.vertices.shape[1] == dim
        assert np.all(np.isfinite(p.vertices)) and p.velocity.shape == (dim,) and np.all(np.isfinite(p.velocity))


def outcome_of(call):
    try:
        return call()
    except config.ConfigError as error:
        return error


# --- text mutations ------------------------------------------------------------------------------


@st.composite
def text_mutation(draw, text):
    """One edit of a scenario file's text."""
    kind = draw(
        st.sampled_from(["delete", "insert", "replace", "duplicate", "truncate", "number", "drop_line", "list_length"])
    )
    i = draw(st.integers(0, len(text)))
    if kind == "delete":
        return text[:i] + text[i + draw(st.integers(1, 20)) :]
    if kind == "insert":
        return (
            text[:i]
            + draw(
                st.text(st.sampled_from("[]{}=,.\"#\n -0123456789.eanf_xyz\\'é\x00\t\udc80"), min_size=1, max_size=4)
            )
            + text[i:]
        )
    if kind == "replace":
        return text[:i] + draw(st.characters()) + text[i + 1 :]
    if kind == "duplicate":
        j = draw(st.integers(i, min(len(text), i + 80)))
        return text[:j] + text[i:j] + text[j:]
    if kind == "truncate":
        return text[:i]
    if kind == "number":
        numbers = list(NUMBER.finditer(text))
        if not numbers:
            return text
        m = numbers[draw(st.integers(0, len(numbers) - 1))]
        return text[: m.start()] + draw(st.sampled_from(TEXT_VALUES)) + text[m.end() :]
    if kind == "drop_line":
        lines = text.splitlines(keepends=True)
        if not lines:
            return text
        del lines[draw(st.integers(0, len(lines) - 1))]
        return "".join(lines)
    # list_length: drop an element of an innermost list, or repeat one
    lists = list(INNER_LIST.finditer(text))
    if not lists:
        return text
    m = lists[draw(st.integers(0, len(lists) - 1))]
    items = [x for x in m.group()[1:-1].split(",") if x.strip()]
    if items and draw(st.booleans()):
        del items[draw(st.integers(0, len(items) - 1))]
    else:
        items.append(items[-1] if items else "1.0")
    return text[: m.start()] + "[" + ",".join(items) + "]" + text[m.end() :]


@st.composite
def mutated_text(draw):
    text = TEXTS[draw(st.sampled_from(sorted(TEXTS)))]
    for _ in range(draw(st.integers(1, 3))):
        text = draw(text_mutation(text))
    return text


@pytest.fixture(scope="module")
def folder():
    with tempfile.TemporaryDirectory() as name:
        yield Path(name)


@FUZZ
@given(text=mutated_text(), as_bytes=st.booleans())
def test_load_of_a_mutated_file_returns_or_refuses(folder, text, as_bytes):
    path = folder / "scene.toml"
    # as_bytes: write lone surrogates through, making the file invalid UTF-8
    path.write_bytes(text.encode("utf-8", "surrogatepass" if as_bytes else "replace"))
    check_outcome(outcome_of(lambda: config.load(path)))


# --- dict mutations ------------------------------------------------------------------------------


def _paths(node, prefix=()):
    """Every (container path, key) in a nested dict/list."""
    if isinstance(node, dict):
        items = node.items()
    elif isinstance(node, list):
        items = enumerate(node)
    else:
        return
    for key, value in items:
        yield prefix, key
        yield from _paths(value, prefix + (key,))


def _at(data, path):
    for key in path:
        data = data[key]
    return data


@st.composite
def mutated_dict(draw):
    data = tomllib.loads(TEXTS[draw(st.sampled_from(sorted(TEXTS)))])
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(data))
        if not paths:
            break
        parent_path, key = paths[draw(st.integers(0, len(paths) - 1))]
        parent = _at(data, parent_path)
        kind = draw(st.sampled_from(["replace", "delete", "wrap", "add_key", "grow", "shrink"]))
        value = parent[key]
        if kind == "replace":
            parent[key] = copy.deepcopy(draw(st.sampled_from(DICT_VALUES)))
        elif kind == "delete":
            del parent[key]
        elif kind == "wrap":
            parent[key] = [value]
        elif kind == "add_key" and isinstance(parent, dict):
            parent[draw(st.sampled_from([key + "s", key[:-1], key.upper(), "extra", "a\nb"]))] = 1.0
        elif kind == "grow" and isinstance(value, list):
            value.append(copy.deepcopy(value[-1]) if value else 1.0)
        elif kind == "shrink" and isinstance(value, list) and value:
            value.pop(draw(st.integers(0, len(value) - 1)))
    return data


@FUZZ
@given(data=mutated_dict())
def test_parse_of_a_mutated_dict_returns_or_refuses(data):
    check_outcome(outcome_of(lambda: config.parse(data)))


@st.composite
def numeric_perturbation(draw):
    """The Fig. 5/6 dicts with one number scaled, negated or nudged: mostly still valid scenes."""
    data = tomllib.loads(TEXTS[draw(st.sampled_from(sorted(TEXTS)))])
    numeric = [
        (p, k)
        for p, k in _paths(data)
        if isinstance(_at(data, p)[k], (int, float)) and not isinstance(_at(data, p)[k], bool)
    ]
    parent_path, key = numeric[draw(st.integers(0, len(numeric) - 1))]
    parent = _at(data, parent_path)
    factor = draw(st.sampled_from([-1.0, 0.0, 0.5, 0.999, 1.001, 2.0, 1e6, 1e300]))
    parent[key] = parent[key] * factor if isinstance(parent[key], float) else int(parent[key] * factor)
    return data


@FUZZ
@given(data=numeric_perturbation())
def test_parse_of_a_perturbed_number_returns_or_refuses(data):
    check_outcome(outcome_of(lambda: config.parse(data)))
