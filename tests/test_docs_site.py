"""The README is a short guide whose commands are the ones CI runs, and the docs site (``mkdocs.yml``,
``docs/``) says what the code has: every service setting and nothing else, every ``nemf`` command it
lists, one table of limits, a page for every file in the navigation and the other way round, and a build
that fetches nothing from the internet. ``mkdocs build --strict`` in ``.ci/run`` checks the links."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import typer
import yaml

from service.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = (ROOT / "README.md").read_text()
CI = (ROOT / ".ci" / "run").read_text()


def _config() -> dict:
    return yaml.safe_load((ROOT / "mkdocs.yml").read_text())


def _table_rows(text: str) -> list[list[str]]:
    """The body rows of the markdown tables in ``text``, as cells."""
    rows = [line for line in text.splitlines() if line.startswith("|")]
    cells = [[c.strip() for c in row.strip("|").split("|")] for row in rows]
    return [c for c in cells if not all(set(x) <= set("-: ") for x in c)]


def _section(text: str, heading: str) -> str:
    return text.split(f"\n## {heading}\n", 1)[1].split("\n## ", 1)[0]


# --- the README ----------------------------------------------------------------------------------------


def test_the_readme_is_a_short_guide():
    assert len(README.splitlines()) <= 300
    for heading in ("## Two commands", "## A first in-betweening", "## Limits, in short", "## Read on"):
        assert heading in README


def test_the_readmes_two_commands_are_what_ci_runs():
    blocks = re.findall(r"```bash\n(.*?)```", _section(README, "Two commands"), re.S)
    install, test = blocks[0].strip(), blocks[1].strip()
    assert install == 'pip install torch==2.13.0 && pip install -e ".[dev]" && nemf serve'
    assert test == "python -m pytest -q"
    assert "pip install --quiet torch==2.13.0" in CI and 'pip install --quiet -e ".[dev,docs]"' in CI
    assert re.search(r"^python -m pytest -q$", CI, re.M)
    assert CI.index("mkdocs build --strict") < CI.index("python -m pytest -q")  # after the install


def test_the_readme_says_how_to_see_the_service_is_up():
    up = _section(README, "Two commands")
    assert "curl -s http://127.0.0.1:8000/health " in up and "/health/ready" in up


def test_the_readme_links_to_pages_that_exist():
    links = re.findall(r"\]\((docs/[^)#]+)", README)
    assert links and [link for link in links if not (ROOT / link).exists()] == []


def test_every_command_the_readme_names_exists():
    named = set(re.findall(r"\bnemf ([a-z][a-z-]+)", README)) - {"serve"}  # `nemf serve` checked below
    assert named and named <= set(_commands()) | {c.split()[0] for c in _commands()}
    assert "serve" in _commands()


# --- the docs site -------------------------------------------------------------------------------------


def _nav_files(nav) -> list[str]:
    if isinstance(nav, str):
        return [nav]
    if isinstance(nav, dict):
        return [f for value in nav.values() for f in _nav_files(value)]
    return [f for item in nav for f in _nav_files(item)]


def test_every_page_is_in_the_navigation_and_every_entry_is_a_page():
    nav = _nav_files(_config()["nav"])
    pages = sorted(str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md"))
    assert sorted(nav) == pages


def test_the_site_builds_offline():
    config = _config()
    assert config["theme"]["name"] == "material" and config["theme"]["font"] is False  # no Google Fonts
    plugins = [p if isinstance(p, str) else next(iter(p)) for p in config["plugins"]]
    assert "offline" in plugins
    # the offline plugin would load its iframe-worker shim from unpkg.com without a local one
    polyfills = config["extra"]["polyfills"]
    assert any("iframe-worker" in p for p in polyfills)
    for asset in polyfills + config.get("extra_javascript", []) + config.get("extra_css", []):
        assert "://" not in asset and (DOCS / asset).is_file(), asset


def test_the_docs_extra_installs_mkdocs_and_material():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    names = {re.split(r"[\[<>=]", d)[0] for d in extras["docs"]}
    assert {"mkdocs", "mkdocs-material"} <= names


def test_the_settings_page_names_every_setting_and_nothing_else():
    page = (DOCS / "reference" / "settings.md").read_text()
    rows = _table_rows(_section(page, "Service settings"))[1:]
    documented = {row[0].strip("`") for row in rows}
    fields = {f"NEMF_{name.upper()}" for name in Settings.model_fields}
    assert documented == fields


def test_every_nemf_variable_the_docs_name_is_a_setting_or_listed():
    page = (DOCS / "reference" / "settings.md").read_text()
    listed = {v.strip("`") for row in _table_rows(page) for v in row[0].split(", ")}
    named = {m for path in DOCS.rglob("*.md") for m in re.findall(r"\bNEMF_[A-Z_]*[A-Z]", path.read_text())}
    named |= set(re.findall(r"\bNEMF_[A-Z_]*[A-Z]", README))
    assert sorted(named - listed) == []


def test_the_limits_page_is_one_table():
    page = (DOCS / "reference" / "limits.md").read_text()
    headers = [line for line in page.splitlines() if line.startswith("| what |")]
    assert len(headers) == 1
    settings = {f"NEMF_{name.upper()}" for name in Settings.model_fields}
    named = set(re.findall(r"\bNEMF_[A-Z_]*[A-Z]", page))
    assert named and named <= settings


def _commands() -> list[str]:
    """Every command of ``nemf`` as it is typed: ``serve``, ``data build``, ..."""
    from nemf_apps.cli import app

    def walk(command, prefix: str) -> list[str]:
        if getattr(command, "commands", None):  # a group (typer's own click, or click's)
            return [n for name, sub in command.commands.items() for n in walk(sub, f"{prefix}{name} ")]
        return [prefix.strip()]

    return walk(typer.main.get_command(app), "")


def test_the_commands_page_lists_every_command_and_only_those():
    page = (DOCS / "reference" / "commands.md").read_text()
    listed = [row[0].strip("`").removeprefix("nemf ") for row in _table_rows(page)[1:]]
    assert sorted(listed) == sorted(_commands())
