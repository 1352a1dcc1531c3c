"""The documentation site: ``mkdocs build --strict`` passes (no broken link, anchor or
reference), writes nothing into the repository, and its generated reference pages list every
config key of the run and of the shipped plugins and every command of the CLI.

The expected keys and commands come from the pydantic models and the Typer app here, not
from the generator (``docs/hooks/gen_ref.py``), so a key the generator drops fails.
"""

from __future__ import annotations

import html
import os
import re
import subprocess
import sys
import typing
from pathlib import Path

import pytest

pytest.importorskip("mkdocs", reason="the docs extra: pip install -e '.[docs]'")
pytest.importorskip("material", reason="the docs extra: pip install -e '.[docs]'")
pytest.importorskip("mkdocstrings_handlers.python", reason="the docs extra")

from pydantic import BaseModel

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_PACKS = ("arena", "drones", "mpe_tag", "pettingzoo", "toy")
#: How the config reference names the entries of a mapping of sub-models.
PLACEHOLDERS = {"teams": "<team>"}


def _snapshot(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*")}


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("site")
    docs_before = _snapshot(ROOT / "docs")
    had_site = (ROOT / "site").exists()
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "NO_MKDOCS_2_WARNING": "1"}
    elsewhere = tmp_path_factory.mktemp("cwd")  # the docs build from any folder
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml")]
        + ["--site-dir", str(out)],
        cwd=elsewhere,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    assert _snapshot(ROOT / "docs") == docs_before, "the build wrote into docs/"
    assert (ROOT / "site").exists() == had_site, "the build wrote site/ into the repository"
    return out


def test_every_path_of_the_config_is_relative_to_it(tmp_path, monkeypatch):
    """``mkdocs build -f /path/to/mkdocs.yml`` from another folder finds the snippets (their
    base path is the config's folder, not the current one), the docs, hooks and sources."""
    from mkdocs.config import load_config

    monkeypatch.chdir(tmp_path)
    cfg = load_config(config_file=str(ROOT / "mkdocs.yml"))
    base = [Path(os.fspath(p)) for p in cfg["mdx_configs"]["pymdownx.snippets"]["base_path"]]
    assert base == [ROOT]
    assert Path(cfg["docs_dir"]) == ROOT / "docs"
    assert all(Path(w).is_relative_to(ROOT) for w in cfg["watch"])
    for css in cfg["extra_css"]:  # the home page's code blocks wrap in the column
        assert "white-space: pre-wrap" in (ROOT / "docs" / css).read_text()


def page(site: Path, uri: str) -> str:
    return (site / uri / "index.html").read_text(encoding="utf-8")


def section(text: str, anchor: str) -> str:
    """The HTML from the heading with id ``anchor`` to the next heading of level 2 or 3,
    unescaped (``teams.&lt;team&gt;`` -> ``teams.<team>``)."""
    start = re.search(rf'<h[1-6][^>]* id="{re.escape(anchor)}"', text)
    assert start, f"no heading with id {anchor!r}"
    end = re.compile(r"<h[23][ >]").search(text, start.end())
    return html.unescape(text[start.start() : end.start() if end else len(text)])


def codes(text: str) -> set[str]:
    return set(re.findall(r"<code>(.*?)</code>", text, flags=re.DOTALL))


def run_keys() -> list[str]:
    """Every key of RunConfig, nested models flattened as the CLI takes them."""
    from spwrap.config.schema import RunConfig

    def is_model(t: object) -> bool:
        return isinstance(t, type) and issubclass(t, BaseModel)

    keys = []
    for name, field in RunConfig.model_fields.items():
        ann, args = field.annotation, typing.get_args(field.annotation)
        if is_model(ann):
            keys += [f"{name}.{sub}" for sub in ann.model_fields]
        elif typing.get_origin(ann) is dict and len(args) == 2 and is_model(args[1]):
            holder = PLACEHOLDERS.get(name, "<name>")
            keys += [name, *(f"{name}.{holder}.{sub}" for sub in args[1].model_fields)]
        else:
            keys.append(name)
    return keys


@pytest.mark.slow
def test_the_site_builds_strict_and_renders_the_python_api(site):
    for uri in (
        "getting-started",
        "concepts",
        "evaluation",
        "samplers",
        "security",
        "plugin-guide",
        *(f"env-packs/{p}" for p in SHIPPED_PACKS),
    ):
        assert (site / uri / "index.html").exists(), uri
    api = page(site, "reference/python/api")
    assert 'id="spwrap.api.run"' in api and 'id="spwrap.api.tournament"' in api
    assert 'id="spwrap.env.vec.selfplay.SelfPlayVecEnv"' in page(site, "reference/python/selfplay")
    assert 'id="spwrap.testing.check_env_pack"' in page(site, "reference/python/testing")


@pytest.mark.slow
def test_config_reference_lists_every_key_of_the_run_and_of_the_shipped_plugins(site):
    from spwrap.plugins.registry import build_registry
    from spwrap.plugins.sampler import SamplerParams

    text = page(site, "reference/config")
    missing = [k for k in run_keys() if k not in codes(section(text, "run"))]
    registry = build_registry()
    assert set(SHIPPED_PACKS) <= set(registry.env_packs.names())
    for name in SHIPPED_PACKS:
        here = codes(section(text, f"env-{name}"))
        fields = registry.env_pack(name).Params.model_fields
        missing += [f"env.{f} (env={name})" for f in fields if f"env.{f}" not in here]
    env_common = codes(section(text, "env-common"))
    missing += [k for k in ("env.wrappers",) if k not in env_common]  # the core's env key
    from spwrap.env.wrappers import WRAPPERS

    missing += [f"wrapper {w}" for w in WRAPPERS if w not in env_common]
    common = codes(section(text, "sampler-common"))
    for name in registry.samplers.names():
        here = codes(section(text, f"sampler-{name}"))
        for f in registry.sampler(name).Params.model_fields:
            key = f"sampler.{f}"
            if key not in here and not (f in SamplerParams.model_fields and key in common):
                missing.append(f"{key} (sampler={name})")
    for name in registry.backends.names():
        here = codes(section(text, f"algo-{name}"))
        missing += [
            f"algo.{f} (algo={name})"
            for f in registry.backend(name).Params.model_fields
            if f"algo.{f}" not in here
        ]
    assert not missing, f"keys missing from the config reference: {missing}"


@pytest.mark.slow
def test_cli_reference_lists_every_command_and_parameter(site):
    import typer.main

    from spwrap.cli.root import app

    text = page(site, "reference/cli")
    group = typer.main.get_command(app)
    assert group.commands
    for name, cmd in group.commands.items():
        if cmd.hidden:
            continue
        here = section(text, name)
        assert f"spwrap {name}" in here
        for param in cmd.params:
            shown = param.opts if param.param_type_name == "option" else [param.name]
            assert all(s in here for s in shown), f"spwrap {name}: {shown} not in the reference"


def test_every_run_key_has_a_description():
    from spwrap.config.schema import RayConfig, RunConfig, TeamConfig

    bare = [
        f"{m.__name__}.{name}"
        for m in (RunConfig, TeamConfig, RayConfig)
        for name, field in m.model_fields.items()
        if not (field.description or "").strip()
    ]
    assert not bare, f"config keys without a description (the reference shows it): {bare}"
