"""The documentation cannot drift: the spec reference is the validator's, the README's spec is a
valid spec flying the shipped one, every link resolves, nothing points outside the repository, and
the examples run."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest
import yaml
from conftest import PROBLEMS, ROOT

from vrbopt import parse_show, solve_show
from vrbopt.specdoc import spec_reference

DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


def test_the_spec_reference_is_generated_from_the_models():
    assert (DOCS / "spec-reference.md").read_text() == spec_reference(), \
        "regenerate: python -m vrbopt.specdoc > docs/spec-reference.md"


def test_the_readme_is_short_and_its_spec_flies_the_shipped_one():
    text = (ROOT / "README.md").read_text()
    assert len(text.split()) < 2000
    example = yaml.safe_load(re.search(r"```yaml\n(.*?)```", text, re.S).group(1))
    shipped = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())
    a, b = solve_show(parse_show(example)), solve_show(parse_show(shipped))
    assert a.diagnostics.passed and (a.samples.position == b.samples.position).all()


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_link_resolves_and_nothing_points_outside(page):
    text = page.read_text()
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if target.startswith(("http://", "https://")):
            continue
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        assert file.exists() and ROOT in file.parents, f"{page.name}: {target}"
        if anchor and file.suffix == ".md":
            heads = {re.sub(r"[^a-z0-9 -]", "", h.lower()).strip().replace(" ", "-")
                     for h in re.findall(r"^#+ (.+)$", file.read_text(), re.M)}
            assert anchor in heads, f"{page.name}: {target}"
    assert "../shared" not in text and "vrb-math" not in text


def test_the_package_refers_to_no_file_outside_the_repository():
    for path in (ROOT / "vrbopt").rglob("*.py"):
        text = path.read_text()
        assert "vrb-math" not in text and "../shared" not in text, path
        for ref in re.findall(r"docs/[\w.-]+\.md", text):
            assert (ROOT / ref).exists(), f"{path}: {ref}"


@pytest.mark.parametrize("script", sorted((ROOT / "examples").glob("*.py")), ids=lambda p: p.name)
def test_the_examples_run(script, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip()
