"""Fuzzed planner configs through ``config check`` and ``simulate``: exit 0, 1 or 2 and one line, never a traceback.

Random mutations of ``postgrasp config show paper-2d`` (a value swapped for another type, NaN, ±inf,
-0.0, a huge integer, a list shortened or lengthened, a key deleted) are written as TOML and run
in-process through :func:`postgrasp.cli.main` (an exception escaping ``main`` is the traceback a user
would see, and fails the test).
"""

from __future__ import annotations

import contextlib
import io
import math
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from postgrasp.cli import main
from postgrasp.io import dump_config
from postgrasp.presets import paper_config

BASE = tomllib.loads(dump_config(paper_config("2d")))


def _paths(doc, prefix=()):
    """Every key path of the parsed config (tables and their values)."""
    for key, value in doc.items():
        yield prefix + (key,)
        if isinstance(value, dict):
            yield from _paths(value, prefix + (key,))


PATHS = sorted(_paths(BASE))

#: Values a mutation puts in place of a field's value.
ODD = [True, False, "x", "", 0, 1, -1, 10**30, -(10**30), 1e308, -0.0, math.nan, math.inf, -math.inf, [], [1],
       ["a", "b"], [[1.0]], {"k": 1}]


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def to_toml(doc: dict) -> str:
    """A small TOML writer: top-level scalars, then one table per dict (nested dicts as sub-tables)."""
    lines: list[str] = []

    def table(d, name):
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict)}
        if name:
            lines.append(f"[{name}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
        for k, v in d.items():
            if isinstance(v, dict):
                table(v, f"{name}.{k}" if name else k)

    table(doc, "")
    return "\n".join(lines) + "\n"


def _copy(x):
    if isinstance(x, dict):
        return {k: _copy(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_copy(v) for v in x]
    return x


@st.composite
def mutated(draw):
    doc = _copy(BASE)
    for _ in range(draw(st.integers(1, 2))):
        path = draw(st.sampled_from(PATHS))
        parent = doc
        for key in path[:-1]:
            parent = parent.get(key) if isinstance(parent, dict) else None
            if not isinstance(parent, dict):
                break
        if not isinstance(parent, dict) or path[-1] not in parent:
            continue
        key, value = path[-1], parent[path[-1]]
        kind = draw(st.sampled_from(["odd", "delete", "shorten", "lengthen", "element"]))
        if kind == "delete":
            del parent[key]
        elif kind == "shorten" and isinstance(value, list) and value:
            parent[key] = value[: draw(st.integers(0, len(value) - 1))]
        elif kind == "lengthen" and isinstance(value, list) and value:
            parent[key] = value + [_copy(value[-1])] * draw(st.integers(1, 3))
        elif kind == "element" and isinstance(value, list) and value:
            i = draw(st.integers(0, len(value) - 1))
            value[i] = draw(st.sampled_from(ODD))
        else:
            parent[key] = draw(st.sampled_from(ODD))
    return doc


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, err.getvalue()


# derandomize: CI runs the same 200 examples every time (a random draw once found a hang in CI only;
# its value now has a test of its own below).
@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=mutated())
def test_mutated_configs_are_exit_0_or_2_and_one_line(tmp_path, doc):
    f = tmp_path / "c.toml"
    f.write_text(to_toml(doc))
    code, err = _run(["config", "check", str(f)])
    assert code in (0, 2), err
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith("postgrasp config check: error: "), err
        return
    code, err = _run(["simulate", "--config", str(f), "--target", "2", "1", "--seed", "1"])
    # 1: the episode ran and missed the threshold (a mutated table may no longer reach the target)
    assert code in (0, 1, 2), err
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith("postgrasp simulate: error: "), err


def test_negative_zero_noise_is_accepted_as_zero(tmp_path):
    f = tmp_path / "c.toml"
    doc = _copy(BASE)
    doc.setdefault("plant", {})["noise_sd"] = -0.0
    f.write_text(to_toml(doc))
    code, err = _run(["simulate", "--config", str(f), "--target", "2", "1"])
    assert code == 0, err


@pytest.mark.parametrize(
    "section, key, value, message",
    [
        ("planner", "horizon", 10**30, "planner.horizon = 1000000000000000000000000000000: must be <= 100"),
        ("task", "max_steps", 10**30, "task.max_steps = 1000000000000000000000000000000: must be <= 1000000"),
        ("actions", "step", 1e308, "actions.step = 1e+308: must be within ±1e+09"),
        ("plant", "effect_error", 1e308, "plant.effect_error = 1e+308: must be within ±1e+09"),
        ("weights", "switching", -1e308, "weights.switching = -1e+308: must be within ±1e+09"),
    ],
)
def test_huge_values_are_refused_before_any_work(tmp_path, section, key, value, message):
    """A horizon of 1e30 once hung CI; a finite 1e308 overflowed a search or a sampler into a traceback."""
    f = tmp_path / "c.toml"
    doc = _copy(BASE)
    doc[section][key] = value
    f.write_text(to_toml(doc))
    code, err = _run(["simulate", "--config", str(f), "--target", "2", "1"])
    assert code == 2
    assert err.strip() == f"postgrasp simulate: error: {message}"
