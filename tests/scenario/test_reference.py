"""The scenario reference (the docs site's page) is generated from the schema: every key of every
table is in it, with its default and constraints, and every registered scheme's gains."""

from __future__ import annotations

import re

from pydantic import BaseModel

from elsync import schemes
from elsync.scenario.reference import reference
from elsync.scenario.schema import Scenario


def _tables(model: type[BaseModel], path: str = ""):
    from elsync.scenario.reference import _model_of

    for key, info in model.model_fields.items():
        sub = _model_of(info.annotation)
        if sub is not None and key != "schemes":
            yield from _tables(sub, f"{path}.{key}" if path else key)
        else:
            yield path, key


def test_every_key_of_every_table_is_documented_under_its_table():
    text = reference()
    sections = dict(re.findall(r"^## `\[+([\w.]+)\]+`\n(.*?)(?=^## )", text + "\n## ", re.M | re.S))
    top = text.split("## `[leader]`")[0]
    seen_as = {}
    for path, key in _tables(Scenario):
        body = sections.get(path, top if not path else None)
        assert body is not None, path
        if "The keys of" in body:  # a table of the same model as one documented before
            seen_as[path] = re.search(r"\[`\[([\w.]+)\]`\]", body)[1]
            body = sections[seen_as[path]]
        assert f"| `{key}` |" in body, (path, key)


def test_defaults_constraints_and_comments_are_the_schema_s():
    text = reference()
    assert "| `t_end` | number | `100.0` | > 0 |" in text
    assert "| `kind` | `\"sine\"` \\| `\"hold\"` \\| `\"circle\"` \\| `\"eight\"` | `\"sine\"` |" in text
    assert "| `wild_probability` | number | `0.0` | ≥ 0, < 1; wild points (outliers)" in text
    assert "| `bias` | list of number | `[0.0, -0.2, 0.0]` | 3 entries |" in text  # the current's
    assert "| `x0` | list of number | required | not empty; native: ship position, or arm joint angles |" in text
    assert "| `separation` | number | `0.0` | constant lateral offset from the leader" in text


def test_every_registered_scheme_has_its_gains_table():
    text = reference()
    for name in schemes.names():
        scheme = schemes.get(name)
        part = text.split(f"### `[schemes.{name}.gains]`")[1].split("###")[0]
        for gain in (*scheme.matrix_gains, *scheme.scalar_gains):
            assert f"| `{gain}` |" in part, (name, gain)
    assert "| `eps` | scalar > 0 | `0.1` |" in text
