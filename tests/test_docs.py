"""docs/plugins.md shows the real example files and covers the context fields and the contract."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from gftd_core.host.guidance import Problem, StepContext
from gftd_core.testing import CHECKS

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "plugins.md").read_text()
EMBEDDED = re.compile(r"<!-- file: (?P<path>\S+) -->\n```\w*\n(?P<body>.*?)```\n", re.S)
EXAMPLE = ROOT / "plugins" / "gftd-speedlimit"


def _embedded() -> dict[str, str]:
    return {m["path"]: m["body"] for m in EMBEDDED.finditer(DOC)}


def test_every_file_of_the_example_plugin_is_shown():
    sources = [EXAMPLE / "pyproject.toml", *EXAMPLE.glob("gftd_speedlimit/*.py"), *EXAMPLE.glob("tests/*.py")]
    files = {str(p.relative_to(ROOT)) for p in sources}
    assert files and files == set(_embedded())


@pytest.mark.parametrize("path", sorted(_embedded()))
def test_shown_files_equal_the_real_ones(path):
    assert _embedded()[path] == (ROOT / path).read_text(), f"docs/plugins.md shows an outdated {path}"


@pytest.mark.parametrize("owner,cls", [("ctx", StepContext), ("problem", Problem)])
def test_every_context_field_is_documented(owner, cls):
    names = [f.name for f in dataclasses.fields(cls)] + (["world"] if cls is StepContext else [])
    missing = [n for n in names if f"`{owner}.{n}`" not in DOC]
    assert not missing, f"docs/plugins.md does not describe {owner}.{missing}"


def test_every_contract_check_is_documented():
    missing = [c.__name__ for c in CHECKS if f"`{c.__name__}`" not in DOC]
    assert not missing, f"docs/plugins.md does not describe contract checks {missing}"


def test_readme_shows_the_default_policy_as_it_is():
    from gftd_core.predict.policy import SamplingPolicy, markdown_table

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert markdown_table(SamplingPolicy.preset("default")) in readme, "README's table of the defaults is stale"
