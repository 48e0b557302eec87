"""The JSON layout every pebs file is written in (:func:`pebs.io.json_text`): read back
equal, and each object or list holding no other on one line."""

from __future__ import annotations

import json
import math

import pytest

from pebs.io import atomic_write_json, json_text

VALUES = [
    {},
    [],
    "text",
    3,
    None,
    {"a": 1, "b": [1, 2.5, None], "c": {"d": "e", "f": True}},
    {"episodes_detail": [{"episode": i, "captured": i % 2 == 0, "steps": 10 * i} for i in range(5)]},
    [[1, 2], [], {"x": []}, [{"y": [3]}]],
    {"unicode \u00e9\u4e2d": ['quote " and \\ backslash'], "empty": {"a": {}, "b": []}},
    {3: "int key", 2.5: "float key", True: "bool key", None: "null key"},
    {"t": (1, (2, 3)), "inf": math.inf},
]


@pytest.mark.parametrize("value", VALUES)
def test_json_text_reads_back_as_json_dumps_does(value):
    assert json.loads(json_text(value)) == json.loads(json.dumps(value))


def test_each_record_is_one_line_and_nesting_is_indented():
    records = [{"episode": i, "polygon": f"test_{i}", "captured": True, "steps": 7} for i in range(3)]
    text = json_text({"seed": 0, "ci95": [0.1, 0.2], "episodes_detail": records})
    assert text.splitlines() == [
        "{",
        '  "seed": 0,',
        '  "ci95": [0.1, 0.2],',
        '  "episodes_detail": [',
        *[f"    {json.dumps(r)}," for r in records[:-1]],
        f"    {json.dumps(records[-1])}",
        "  ]",
        "}",
    ]


def test_atomic_write_json_writes_json_text_and_a_newline(tmp_path):
    value = {"players": {"pursuer": {"name": "rls"}}, "episodes": 2}
    path = atomic_write_json(tmp_path / "out.json", value)
    assert path.read_text() == json_text(value) + "\n"
    assert json.loads(path.read_text()) == value
