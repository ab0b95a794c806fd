"""The scenario file's reference, generated from the schema itself (the docs site's
``scenarios`` page): every table and key of :class:`~elsync.scenario.Scenario` with its type,
default and constraints, the table's docstring and the comment the schema gives the key; and
the ``[schemes.NAME.gains]`` tables of the registered schemes."""

from __future__ import annotations

import inspect
import io
import re
import tokenize
import types
import typing
from typing import Any, Literal, get_args, get_origin

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from elsync import schemes
from elsync.scenario.schema import Scenario, scheme_table


def reference() -> str:
    """The reference as Markdown."""
    out = ["A scenario is a TOML file; every key below may also be set with `--set KEY=VALUE` "
           "(`elsync run`, `check`, `tune`, `codegen`, `leader`), a grid axis of `elsync sweep --grid KEY=V1,V2` (a "
           "key held fixed in a sweep: a grid of one value, `--grid KEY=V`), "
           "or a keyword of `elsync.run` (`follower__x0=[…]`, or `**{\"follower.x0\": […]}`). "
           "A key left out takes its default; a key the schema does not know is refused, naming it.\n",
           "`extends = \"paper/nominal\"` (a packaged name, or the path of another scenario file: a relative one "
           "from this file's folder first, then from the working directory) starts from that scenario: this "
           "file's tables are merged into its tables key by key, a value (a list included) replacing the one "
           "beneath; chains of up to 8 files. Every packaged variant is written so (`src/elsync/scenario/paper/`). "
           "Without `[control_model]` the follower's controller uses the follower's own plant.\n"]  # fmt: skip
    _table(out, Scenario, "", "The scenario (top level)", {})
    out.append("## `[schemes.NAME.gains]`\n")
    out.append("One table per scheme the scenario gives gains for; `kinematic` and `dynamic` are required. A matrix "
               "gain is a number (times the identity), a list (the diagonal) or a list of lists (the matrix; "
               "symmetric positive definite). The registered schemes:\n")  # fmt: skip
    for name in schemes.names():
        scheme = schemes.get(name)
        gains = scheme_table(scheme).model_fields["gains"].annotation
        doc = inspect.getdoc(type(scheme)) or ""
        out.append(f"### `[schemes.{name}.gains]`\n\n{_first_paragraph(doc)}\n")
        out.append("| key | kind | default |\n|---|---|---|")
        for key, info in gains.model_fields.items():
            kind = "matrix (n × n, SPD)" if key in scheme.matrix_gains else "scalar > 0"
            out.append(f"| `{key}` | {kind} | {_default(info)} |")
        out.append("")
    return "\n".join(out)


def _table(out: list[str], model: type[BaseModel], path: str, title: str, seen: dict, listed: bool = False) -> None:
    heading = f"[[{path}]]" if listed else f"[{path}]" if path else ""
    out.append(f"## `{heading}`\n" if path else f"## {title}\n")
    if model in seen:
        anchor = re.sub(r"[^a-z0-9_]", "", seen[model].lower())
        out.append(f"The keys of [`{seen[model]}`](#{anchor}).\n")
        return
    seen[model] = heading
    comments = {k: v for base in reversed(model.__mro__) if isinstance(base, type) and issubclass(base, BaseModel)
                for k, v in _field_comments(base).items()}  # fmt: skip
    doc = "" if model is Scenario or not model.__doc__ else inspect.getdoc(model)
    if doc and not doc.startswith("Usage docs"):
        out.append(_markdown(doc) + "\n")
    rows, nested = [], []
    for key, info in model.model_fields.items():
        sub = _model_of(info.annotation)
        if sub is not None and key != "schemes":
            nested.append((key, sub, info))
            continue
        if key == "schemes":
            rows.append("| `schemes` | tables | required | see [`[schemes.NAME.gains]`](#schemesnamegains) |")
            continue
        note = comments.get(key, "")
        rows.append(f"| `{key}` | {_type(info.annotation)} | {_default(info)} | {_constraints(info)}"
                    f"{'; ' if note and _constraints(info) else ''}{note} |")  # fmt: skip
    if rows:
        out.append("| key | type | default | notes |\n|---|---|---|---|")
        out.extend(rows)
        out.append("")
    for key, sub, info in nested:
        listed = get_origin(_strip(info.annotation)) is list
        name = f"{path}.{key}" if path else key
        _table(out, sub, name, key, seen, listed)


def _strip(annotation: Any) -> Any:
    """``Annotated[X, …]`` → ``X``; ``X | None`` → ``X``."""
    while get_origin(annotation) is typing.Annotated:
        annotation = get_args(annotation)[0]
    if get_origin(annotation) in (types.UnionType, typing.Union):
        args = [a for a in get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return _strip(args[0])
    return annotation


def _model_of(annotation: Any) -> type[BaseModel] | None:
    """The model a field holds (or holds a list of), if any."""
    a = _strip(annotation)
    if get_origin(a) is list:
        a = _strip(get_args(a)[0])
    return a if isinstance(a, type) and issubclass(a, BaseModel) else None


def _type(annotation: Any) -> str:
    a = annotation
    while get_origin(a) is typing.Annotated:
        a = get_args(a)[0]
    origin = get_origin(a)
    if origin in (types.UnionType, typing.Union):
        parts = [_type(x) for x in get_args(a) if x is not type(None)]
        text = " or ".join(dict.fromkeys(parts))
        return text + (" (optional)" if type(None) in get_args(a) else "")
    if origin is Literal:
        return " \\| ".join(f'`"{v}"`' for v in get_args(a))
    if origin is list:
        return f"list of {_type(get_args(a)[0])}"
    if origin is dict:
        return "table"
    names = {float: "number", int: "integer", str: "string", bool: "boolean"}
    return names.get(a, getattr(a, "__name__", str(a)))


def _default(info: FieldInfo) -> str:
    if info.is_required():
        return "required"
    value = info.get_default(call_default_factory=True)
    if value is None:
        return "—"
    if isinstance(value, BaseModel):
        return "(table)"
    return f"`{value!r}`".replace("'", '"').replace("True", "true").replace("False", "false")


def _constraints(info: FieldInfo) -> str:
    words = {"gt": ">", "ge": "≥", "lt": "<", "le": "≤", "min_length": "at least", "max_length": "at most"}
    found = []
    for meta in _all_metadata(info):
        for attr, word in words.items():
            value = getattr(meta, attr, None)
            if value is not None:
                found.append(f"{word} {value}" + (" entries" if "length" in attr else ""))
        pattern = getattr(meta, "pattern", None)
        if pattern:
            found.append(f"matches `{pattern}`")
    text = ", ".join(dict.fromkeys(found))
    text = re.sub(r"at least (\d+) entries, at most \1 entries", r"\1 entries", text)
    return text.replace("at least 1 entries", "not empty")


def _all_metadata(info: FieldInfo) -> list:
    out = list(info.metadata)
    a = info.annotation
    while True:
        while get_origin(a) is typing.Annotated:
            out += list(get_args(a)[1:])
            a = get_args(a)[0]
        if get_origin(a) in (types.UnionType, typing.Union):
            args = [x for x in get_args(a) if x is not type(None)]
            if len(args) == 1:
                a = args[0]
                continue
        return out


def _field_comments(model: type[BaseModel]) -> dict[str, str]:
    """The comment the schema's source gives each field: on its line, or the lines just above."""
    try:
        source = inspect.getsource(model)
    except (OSError, TypeError):
        return {}
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT and "fmt:" not in tok.string and "noqa" not in tok.string:
            comments[tok.start[0]] = tok.string.lstrip("# ").strip()
    lines, out = source.splitlines(), {}
    for i, line in enumerate(lines, start=1):
        match = re.match(r"\s{4}([a-zA-Z_]\w*)\s*:", line)
        if not match or match[1] not in model.model_fields:
            continue
        above, j = [], i - 1
        while j in comments and lines[j - 1].strip().startswith("#"):
            above.insert(0, comments[j])
            j -= 1
        text = " ".join([*above, comments.get(i, "")]).strip()
        if text:
            out[match[1]] = text.replace("|", "\\|")
        comments.pop(i, None)  # (a comment is the field's it sits beside, not also the next one's)
    return out


def _first_paragraph(doc: str) -> str:
    return _markdown(doc.split("\n\n")[0].replace("\n", " "))


def _markdown(doc: str) -> str:
    """A docstring's reST inline markup as Markdown: ``x`` → `x`, :class:`~a.b.C` → `C`."""
    doc = re.sub(r":\w+:`~?(?:[\w.]+\.)?([\w]+)`", r"`\1`", doc)
    return doc.replace("``", "`")
