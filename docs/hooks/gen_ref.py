"""mkdocs hook: the command line and configuration reference pages, generated at build time.

Nothing here is typed by hand: ``reference/cli.md`` walks the commands of the Typer app
(``spwrap.cli.root.app``, converted to click by ``typer.main.get_command``) and their parameters;
``reference/config.md`` walks the pydantic models of a run's config (``RunConfig`` and the
models nested in it, such as ``TeamConfig``) and the parameter model of every registered
plugin (``spwrap.plugins.registry.build_registry()``: samplers, backends, env packs). The pages
exist only in the build (``on_files`` adds them as generated files); nothing is written into
``docs/``.

Run it by hand to see a page: ``python docs/hooks/gen_ref.py config`` (or ``cli``).
"""

from __future__ import annotations

import inspect
import json
import re
import sys
import types
import typing
from collections.abc import Iterator
from typing import Any

CLI_PAGE = "reference/cli.md"
CONFIG_PAGE = "reference/config.md"
#: ``teams.<team>``: the placeholder of a mapping of sub-models, by the key that holds it.
PLACEHOLDERS = {"teams": "<team>"}


# --- types, defaults, constraints ---------------------------------------------------------
def type_name(ann: Any) -> str:
    """A config value's type as a user reads it: ``int``, ``"episode" | "rollout"``, ..."""
    if ann is None or ann is type(None):
        return "null"
    origin = typing.get_origin(ann)
    args = typing.get_args(ann)
    if origin is typing.Literal:
        return " | ".join(json.dumps(a) for a in args)
    if origin is typing.Annotated:
        return type_name(args[0])
    if origin in (typing.Union, types.UnionType):
        return " | ".join(type_name(a) for a in args)
    if origin in (list, tuple, dict, set):
        inner = ", ".join("..." if a is Ellipsis else type_name(a) for a in args)
        return f"{origin.__name__}[{inner}]" if inner else origin.__name__
    if ann is Any:
        return "any"
    return getattr(ann, "__name__", str(ann).replace("typing.", ""))


def _plain(value: Any) -> Any:
    from pydantic import BaseModel

    if isinstance(value, BaseModel):
        return value.model_dump(mode="json")
    if isinstance(value, tuple):
        return list(value)
    return value


def default_text(field: Any) -> str:
    """The default as it would be written in ``config.yaml`` (JSON/YAML scalars)."""
    from pydantic_core import PydanticUndefined

    if field.default_factory is not None:
        value = field.default_factory()
    elif field.default is PydanticUndefined:
        return "(required)"
    else:
        value = field.default
    try:
        return json.dumps(_plain(value))
    except TypeError:
        return str(value)


def constraints(field: Any) -> str:
    """``>= 1``, ``<= 2147483647``, ... of a field (also inside ``Annotated`` element types)."""
    out = []
    metas = list(getattr(field, "metadata", ()))
    for arg in typing.get_args(field.annotation):  # tuple[Length, ...] with Length Annotated
        if typing.get_origin(arg) is typing.Annotated:
            metas.extend(
                m for a in typing.get_args(arg)[1:] for m in (getattr(a, "metadata", None) or [a])
            )
    for m in metas:
        for attr, sign in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
            v = getattr(m, attr, None)
            if v is not None:
                out.append(f"{sign} {v}")
    return ", ".join(dict.fromkeys(out))


def _cell(text: str) -> str:
    """One table cell: one line, ``|`` escaped outside code spans (inside them a table
    never splits)."""
    parts = " ".join(str(text).split()).split("`")
    return "`".join(p if i % 2 else p.replace("|", "\\|") for i, p in enumerate(parts))


def _code(text: str) -> str:
    return f"`{text}`" if text else ""


def _model(ann: Any) -> type | None:
    from pydantic import BaseModel

    return ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None


# --- config keys ---------------------------------------------------------------------------
def model_rows(model: type, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``(dotted key, FieldInfo)`` of every field of ``model``, nested models flattened:
    a sub-model field ``ray`` gives ``ray.address``; ``dict[str, Model]`` (``teams``) gives
    ``teams.<team>.agents``."""
    for name, field in model.model_fields.items():
        key = f"{prefix}{name}"
        sub = _model(field.annotation)
        args = typing.get_args(field.annotation)
        if typing.get_origin(field.annotation) is dict and len(args) == 2 and _model(args[1]):
            yield key, field
            yield from model_rows(args[1], f"{key}.{PLACEHOLDERS.get(key, '<name>')}.")
        elif sub is not None:
            yield from model_rows(sub, f"{key}.")
        else:
            yield key, field


def key_table(rows: list[tuple[str, Any]], notes: dict[str, str] | None = None) -> str:
    """A table of keys: the key, its type and default (and the bounds the model checks),
    its description."""
    lines = ["| key | type, default | description |", "| --- | --- | --- |"]
    for key, field in rows:
        desc = (notes or {}).get(key) or field.description or ""
        what = f"{_code(type_name(field.annotation))}, default {_code(default_text(field))}"
        bounds = constraints(field)
        if bounds:
            what += f"<br>{bounds.replace('<', '&lt;').replace('>', '&gt;')}"
        lines.append(f"| `{key}` | {_cell(what)} | {_cell(desc)} |")
    return "\n".join(lines)


def _doc(obj: Any) -> str:
    return inspect.cleandoc(obj.__doc__) if obj.__doc__ else ""


def _own_doc(cls: type, *bases: type) -> str:
    """The class docstring if the class wrote one and is none of ``bases`` (whose docstring
    the page shows once)."""
    doc = cls.__dict__.get("__doc__")
    return inspect.cleandoc(doc) if doc and cls not in bases else ""


def _paragraph(text: str) -> str:
    return " ".join(inspect.cleandoc(text).split())


def _same_field(a: Any, b: Any) -> bool:
    """Whether a plugin's field is the inherited one unchanged (FieldInfo has no equality)."""
    return (
        a.annotation == b.annotation
        and default_text(a) == default_text(b)
        and a.description == b.description
        and constraints(a) == constraints(b)
    )


def _source(entry: Any) -> str:
    return f"{entry.package} {entry.version}".strip()


def wrapper_section() -> list[str]:
    """``env.wrappers``, the key every pack takes (not a pack parameter: the core applies
    it), with every wrapper it can name and that wrapper's arguments."""
    from spwrap.env.wrappers import EXCLUDED, WRAPPERS, format_signature

    lines = [
        "### Every env pack {#env-common}",
        "",
        "| key | type | default | description |",
        "| --- | --- | --- | --- |",
        "| `env.wrappers` | list of `{name: WRAPPER, ARG: VALUE, ...}` | `[]` | SuperSuit "
        "wrappers applied in order to every env the run makes, kept with each version "
        "([preprocessing](../preprocessing.md)); on the command line "
        "`env.wrappers=frame_stack_v1:stack_size=4,clip_actions_v0` |",
        "",
        "The wrappers it can name, with their arguments and defaults:",
        "",
        "| wrapper | arguments | what it does |",
        "| --- | --- | --- |",
    ]
    lines += [
        f"| `{name}` | {_code(format_signature(name))} | {_cell(what)} |"
        for name, what in WRAPPERS.items()
    ]
    lines += [
        "",
        "Refused, with the reason: "
        + "; ".join(f"`{name}` ({why})" for name, why in EXCLUDED.items())
        + ".",
        "",
    ]
    return lines


def config_markdown(registry: Any = None) -> str:
    """The configuration reference: every key ``spwrap run`` accepts."""
    from spwrap.config import schema as config
    from spwrap.config.tree import PLUGIN_SECTIONS
    from spwrap.errors import SpwrapError
    from spwrap.params import PluginParams
    from spwrap.plugins.envpack import EnvPack
    from spwrap.plugins.registry import build_registry
    from spwrap.plugins.sampler import SamplerParams

    reg = registry or build_registry()
    sections = PLUGIN_SECTIONS
    catalogs = {"env": reg.env_packs, "sampler": reg.samplers, "algo": reg.backends}
    kinds = {"env": "env pack", "sampler": "sampler", "algo": "backend"}
    plugin_links = {
        s: ", ".join(f"[`{n}`](#{s}-{n})" for n in catalogs[s].names()) for s in sections
    }
    notes = {
        s: f"the {kinds[s]} by name (`{s}=NAME`, short for `{s}.name=NAME`): "
        f"{plugin_links[s]}; its parameters are `{s}.<param>` keys, below"
        for s in sections
    }
    notes["teams"] = (
        "one entry per team: `teams.<team>=PATTERNS` is short for "
        "`teams.<team>.agents=PATTERNS` (agent ids or glob patterns, "
        "comma-separated: `teams.predator='adversary_*'`)"
    )
    notes["teams.<team>.algo"] = (
        f"this team's backend (`teams.<team>.algo=NAME`: "
        f"{plugin_links['algo']}) and its parameters "
        f"(`teams.<team>.algo.<param>`); default: `algo`"
    )
    out = [
        "# Configuration keys",
        "",
        "Generated from the pydantic models when the site is built: the run's own keys "
        "(`spwrap.config.schema.RunConfig` and the models nested in it) and the parameter model of "
        "every plugin registered in the environment that built this page "
        "(`spwrap.plugins.registry.build_registry()`). `spwrap run KEY=VALUE ...`, a `--config` "
        "file (YAML or TOML) and `spwrap.api.run([...])` take the same keys; later sources "
        "win, and an unknown key or a parameter the chosen plugin does not have is an "
        "error. Under each type and default are the bounds the model checks.",
        "",
        "## Run keys {#run}",
        "",
        _doc(config.RunConfig),
        "",
    ]
    rows = list(model_rows(config.RunConfig))
    out += [key_table(rows, notes), ""]

    def plugin_section(
        section: str, entry: Any, params: type, extra: list[str], rows: list[tuple[str, Any]]
    ) -> list[str]:
        lines = [f"### `{section}={entry.name}` {{#{section}-{entry.name}}}", ""]
        doc = _paragraph(getattr(entry.item, "doc", "") or "")
        if doc:
            lines += [f"{doc.rstrip('.')}.", ""]
        lines += [
            f"From the package `{_source(entry)}`; parameter model "
            f"`{params.__module__}.{params.__qualname__}`.",
            "",
        ]
        own = _own_doc(params, PluginParams, SamplerParams)
        if own:
            lines += [own, ""]
        lines += extra
        lines += [key_table(rows) if rows else "No parameters of its own.", ""]
        return lines

    # env packs
    out += [
        "## Env packs: `env.*` {#env}",
        "",
        "`env=NAME` chooses the pack; `env.<param>=VALUE` sets its parameters.",
        "",
        *wrapper_section(),
    ]
    for entry in reg.env_packs.entries():
        pack = entry.item
        extra = []
        try:
            spec = pack.team_spec(pack.params())
            teams = "; ".join(f"`{t}`: `{', '.join(p)}`" for t, p in spec.patterns.items())
        except SpwrapError:
            teams = "none by default: give them with `teams.<team>=PATTERNS`"
        extra.append(f"- teams: {teams}")
        try:
            bots = sorted(pack.scripted_opponents(pack.params()))
        except SpwrapError:
            bots = []
        extra.append(
            "- scripted opponents (`sampler.scripted=NAME`): "
            + (", ".join(f"`{b}`" for b in bots) or "none")
        )
        batched = type(pack).make_batched_env is not EnvPack.make_batched_env
        extra += [f"- batched core (`batched=true`): {'yes' if batched else 'no'}", ""]
        out += plugin_section(
            "env", entry, pack.Params, extra, list(model_rows(pack.Params, "env."))
        )

    # samplers
    common = SamplerParams.model_fields
    out += [
        "## Samplers: `sampler.*` {#sampler}",
        "",
        "`sampler=NAME` chooses the sampler; `sampler.<param>=VALUE` sets its parameters.",
        "",
        "### Every sampler {#sampler-common}",
        "",
        _doc(SamplerParams),
        "",
        key_table(list(model_rows(SamplerParams, "sampler."))),
        "",
    ]
    for entry in reg.samplers.entries():
        params = entry.item.Params
        rows = [
            (k, f)
            for k, f in model_rows(params, "sampler.")
            if k.split(".", 1)[1] not in common or not _same_field(f, common[k.split(".", 1)[1]])
        ]
        extra = ["It also takes the parameters of [every sampler](#sampler-common).", ""]
        if callable(getattr(params, "base_values", None)):
            extra = [
                "It also takes the parameters of [every sampler](#sampler-common) and "
                "those of its base sampler (`sampler.base`), as `sampler.<param>` keys "
                "too.",
                "",
            ]
        out += plugin_section("sampler", entry, params, extra, rows)

    # backends
    out += [
        "## Backends: `algo.*` {#algo}",
        "",
        "`algo=NAME` chooses the backend of every team; `algo.<param>=VALUE` sets its "
        "parameters. `teams.<team>.algo=NAME` and `teams.<team>.algo.<param>=VALUE` "
        "take the same parameters for one team.",
        "",
    ]
    for entry in reg.backends.entries():
        out += plugin_section(
            "algo", entry, entry.item.Params, [], list(model_rows(entry.item.Params, "algo."))
        )
    return "\n".join(out) + "\n"


# --- command line --------------------------------------------------------------------------
def _click_app(app: Any = None) -> Any:
    import typer.main

    if app is None:
        from spwrap.cli.root import app
    return typer.main.get_command(app)


def cli_commands(app: Any = None) -> list[tuple[str, Any, Any]]:
    """``(name, click command, click context)`` of every registered command, in order."""
    group = _click_app(app)
    root = group.context_class(group, info_name="spwrap")
    out = []
    for name in group.list_commands(root):
        cmd = group.get_command(root, name)
        if cmd is None or cmd.hidden:
            continue
        out.append((name, cmd, cmd.context_class(cmd, info_name=name, parent=root)))
    return out


def _usage(name: str, cmd: Any, ctx: Any) -> str:
    parts = [f"spwrap {name}"]
    if any(p.param_type_name == "option" for p in cmd.get_params(ctx)):
        parts.append("[OPTIONS]")
    for p in cmd.get_params(ctx):
        if p.param_type_name != "argument":
            continue
        meta = (p.name or "").upper()
        if p.nargs == -1:
            meta += "..."
        parts.append(meta if p.required else f"[{meta}]")
    return " ".join(parts)


def cli_markdown(app: Any = None) -> str:
    """The command line reference: every command, its usage, arguments and options."""
    group = _click_app(app)
    out = [
        "# Command line",
        "",
        "Generated from the Typer app `spwrap.cli.root.app` when the site is built: its commands "
        "and their parameters, as `spwrap COMMAND --help` shows them. Every command is a "
        "thin layer over the function of the same name in `spwrap.api` (see the "
        "[Python API](python/api.md)); `key=value` arguments are the "
        "[configuration keys](config.md) or the command's own options.",
        "",
        f"{inspect.cleandoc(group.help or '')}",
        "",
        "Exit codes: `0` done; `1` bad input or a fault (one `error: ...` line on stderr); "
        "`130` interrupted (Ctrl-C).",
        "",
        "| command | what it does |",
        "| --- | --- |",
    ]
    commands = cli_commands(app)
    for name, cmd, _ in commands:
        out.append(f"| [`spwrap {name}`](#{name}) | {_cell(cmd.get_short_help_str(200))} |")
    out.append("")
    for name, cmd, ctx in commands:
        out += [
            f"## `spwrap {name}` {{#{name}}}",
            "",
            inspect.cleandoc(cmd.help or ""),
            "",
            "```",
            _usage(name, cmd, ctx),
            "```",
            "",
        ]
        rows = []
        for p in cmd.get_params(ctx):
            record = p.get_help_record(ctx)
            if record is None:
                continue
            what, help_text = record
            kind = "argument" if p.param_type_name == "argument" else "option"
            rows.append(f"| {_cell(_code(what))} | {kind} | {_cell(help_text)} |")
        if rows:
            out += ["| parameter | kind | help |", "| --- | --- | --- |", *rows, ""]
    return "\n".join(out) + "\n"


# --- the mkdocs hook -----------------------------------------------------------------------
PAGES = {CLI_PAGE: cli_markdown, CONFIG_PAGE: config_markdown}


def on_files(files: Any, config: Any) -> Any:
    """Add the generated pages to the build (in memory: nothing is written to ``docs/``)."""
    from mkdocs.structure.files import File

    for uri, make in PAGES.items():
        existing = files.get_file_from_path(uri)
        if existing is not None:
            files.remove(existing)
        files.append(File.generated(config, uri, content=make()))
    return files


#: A Sphinx role of a docstring as mkdocstrings renders it: ``:class:`~spwrap.env.teams.TeamSpec` ``.
SPHINX_ROLE = re.compile(r":(?:class|meth|func|mod|data|attr|obj|exc):<code>(~?)([\w.]+)</code>")


def _role_to_autoref(match: re.Match[str]) -> str:
    short, target = match.groups()
    title = target.rsplit(".", 1)[-1] if short else target
    return f'<autoref identifier="{target}" optional><code>{title}</code></autoref>'


def on_page_content(html: str, page: Any, config: Any, files: Any) -> str:
    """The docstrings' Sphinx roles as links (mkdocs-autorefs resolves them after this, a
    target that is not rendered anywhere stays plain code)."""
    return SPHINX_ROLE.sub(_role_to_autoref, html)


if __name__ == "__main__":
    which = sys.argv[1] if len(sys.argv) > 1 else "config"
    sys.stdout.write({"cli": cli_markdown, "config": config_markdown}[which]())
