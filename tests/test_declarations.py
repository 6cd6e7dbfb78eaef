"""Names, capabilities and the version are each declared once, where they are owned."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from extras import needs

import postgrasp as pg
from postgrasp.plants import INFO_KEYS, PLANT_KINDS, StatefulPlant, TablePlant, make_plant
from postgrasp.search import SEARCH_METHODS
from postgrasp.search.registry import METHODS
from postgrasp.validation import choices


def test_search_methods_are_the_registry():
    assert SEARCH_METHODS == ("auto", *METHODS) == choices("planner.search")
    with pytest.raises(pg.ConfigError, match="must be one of auto, exhaustive, branch_and_bound, dp"):
        pg.paper_config().replace(search="fast")


def test_plant_kinds_are_the_factory():
    assert PLANT_KINDS == choices("plant.kind") == ("table", "mujoco")
    assert isinstance(make_plant(pg.paper_config()), TablePlant)


def test_the_version_has_one_source():
    pyproject = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert "version" not in pyproject["project"] and "version" in pyproject["project"]["dynamic"]
    assert pyproject["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "postgrasp.__version__"}
    assert isinstance(pg.__version__, str) and pg.__version__.count(".") == 2


def _reported(plant, steps=3):
    keys = set(plant.reset(seed=0).info)
    for a in range(steps):
        keys |= set(plant.apply(a % 2).info)
    return keys


def test_the_table_plant_declares_what_it_reports():
    plant = TablePlant(pg.paper_config(), seed=0)
    assert _reported(plant) == TablePlant.info_keys and TablePlant.info_keys <= set(INFO_KEYS)
    assert not isinstance(plant, StatefulPlant)


@needs.mujoco
def test_the_mujoco_plant_declares_what_it_reports():
    from postgrasp.plants.mujoco import MujocoPlant

    plant = MujocoPlant(seed=0)
    assert _reported(plant, steps=1) == MujocoPlant.info_keys and MujocoPlant.info_keys <= set(INFO_KEYS)
    assert isinstance(plant, StatefulPlant)


def test_library_errors_name_parameters_and_the_cli_names_flags():
    from postgrasp.cli import as_flags
    from postgrasp.executors import run_specs
    from postgrasp.experiments import paper_protocol

    with pytest.raises(pg.InputError) as err:
        run_specs(paper_protocol(repeats=1, trials=1), workers=0)
    assert str(err.value) == "workers = 0: must be an integer >= 1"
    assert as_flags(err.value) == "--workers = 0: must be an integer >= 1"
    assert as_flags(pg.ConfigError("weights.pose", -1.0, "must be >= 0")) == "weights.pose = -1.0: must be >= 0"
    src = Path(pg.__file__).parent
    library = [p for p in src.rglob("*.py") if p.name not in ("cli.py", "cliutil.py") and "commands" not in p.parts]
    for path in library:
        text = path.read_text()
        for flag in ("--out", "--workers", "--executor", "--log", "--csv", "--fresh", "--target"):
            assert f'"{flag}"' not in text and f"{flag}," not in text, (path.name, flag)
