"""The one JSON parser (issue 24, item 4): an object naming a key twice is refused with both places;
anything else parses as json.loads parses it. Checked against an independent finder of repeated keys
on random documents, and every reader of the package goes through it."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from twinguard.verifier.core.errors import show_name
from twinguard.verifier.core.jsonread import DuplicateKeyError, LineTooLong, lines, loads, not_json

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ("twinguard", "generator", "verifier", "reports", "models")

keys = st.text(alphabet=st.sampled_from('ab"\\\u00e9\n'), min_size=0, max_size=3)
scalars = st.none() | st.booleans() | st.integers(-5, 5) | st.text(alphabet='ab",:{}[]\\', max_size=4)
values = st.recursive(
    scalars, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(keys, inner, max_size=3), max_leaves=12
)


def repeats(text: str) -> bool:
    """Does some object of ``text`` name a key twice? (json's own pairs, counted here.)"""
    found = []

    def hook(pairs):
        names = [k for k, _ in pairs]
        found.append(len(names) != len(set(names)))
        return dict(pairs)

    json.loads(text, object_pairs_hook=hook)
    return any(found)


def objects(node) -> list[dict]:
    """Every non-empty object of a document."""
    if isinstance(node, dict):
        return ([node] if node else []) + [o for v in node.values() for o in objects(v)]
    if isinstance(node, list):
        return [o for v in node for o in objects(v)]
    return []


def dump(node, target, sep: str) -> str:
    """``node`` as JSON text; the object ``target`` (by identity) names its first key once more,
    before its own pair: json.loads, where the last one wins, reads the original document."""
    if isinstance(node, dict):
        pairs = [f"{json.dumps(k)}:{sep}{dump(v, target, sep)}" for k, v in node.items()]
        if node is target:
            pairs.insert(0, f'{json.dumps(next(iter(node)))}:{sep}"forged"')
        return "{" + f",{sep}".join(pairs) + "}"
    if isinstance(node, list):
        return "[" + f",{sep}".join(dump(v, target, sep) for v in node) + "]"
    return json.dumps(node)


def with_repeat(doc, rnd) -> str:
    """``doc``'s JSON text, now and then with a repeated key in one of its objects."""
    found = objects(doc)
    target = rnd.choice(found) if found and rnd.random() < 0.8 else None
    return dump(doc, target, rnd.choice(["", " ", "\n"]))


@given(doc=values, rnd=st.randoms(use_true_random=False))
def test_a_repeated_key_is_refused_and_nothing_else(doc, rnd):
    text = with_repeat(doc, rnd)
    if not repeats(text):
        assert loads(text) == json.loads(text)
        return
    with pytest.raises(DuplicateKeyError) as e:
        loads(text)
    # both places name the key itself
    first, again = e.value.first, e.value.pos
    assert first < again
    assert json.decoder.scanstring(text, first + 1)[0] == e.value.key
    assert json.decoder.scanstring(text, again + 1)[0] == e.value.key
    assert not_json(e.value).startswith(f'ambiguous JSON (the key "{show_name(e.value.key)}" appears twice')


@pytest.mark.parametrize(
    "text, where",
    [
        ('{"action": "gentle_north", "action": "aggressive_north"}', "columns 2 and 28"),
        ('{\n "a": 1,\n "b": {"a": 2},\n "\\u0061": 3\n}', "lines 2 and 4"),
        ('[{"k": "a,\\"k\\":", "k": 1}]', "columns 3 and 20"),
        ('{"x": [{"y": 1, "y": 2}]}', "columns 9 and 17"),
    ],
)
def test_the_message_names_the_key_and_both_places(text, where):
    with pytest.raises(ValueError) as e:
        loads(text)
    assert not_json(e.value).endswith(f"appears twice in one object, {where})")


def test_other_errors_read_as_before():
    with pytest.raises(ValueError) as e:
        loads('{"a": 1,}')
    assert not_json(e.value) == "not JSON (Expecting property name enclosed in double quotes, column 9)"
    assert loads('{"a": {"a": {"a": 1}}, "b": [{"a": 2}, {"a": 3}]}')["b"][1] == {"a": 3}


def test_every_json_reader_of_the_package_goes_through_the_strict_parser():
    """No module but jsonread.py parses JSON itself (json.load, json.loads, JSONDecoder)."""
    found = []
    for folder in PACKAGE:
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.name == "jsonread.py" or ".venv" in path.parts:
                continue
            for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if (
                    re.search(r"\bjson\.(loads?|JSONDecoder)\b|\bfrom json import\b", line)
                    and "json.loads'" not in line
                ):
                    found.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not found, "\n".join(found)


# -- bounded lines (issue 24, item 6) -------------------------------------------------------------


class Zeros(io.RawIOBase):
    """An endless input (like /dev/zero) that counts the bytes it was asked for."""

    def __init__(self):
        self.given = 0

    def readable(self):
        return True

    def readinto(self, b):
        b[:] = bytes(len(b))
        self.given += len(b)
        return len(b)


def test_a_line_without_end_is_refused_after_limit_plus_one_bytes():
    raw = Zeros()
    with pytest.raises(LineTooLong, match="longer than 1,000 bytes"):
        list(lines(io.BufferedReader(raw, buffer_size=256), 1000))
    assert raw.given <= 1000 + 1 + 256  # the line was never read whole


@given(
    parts=st.lists(st.binary(max_size=12).map(lambda b: b.replace(b"\n", b"")), max_size=6),
    end=st.booleans(),
    limit=st.integers(0, 10),
)
def test_lines_are_the_split_of_the_input_up_to_the_first_long_one(parts, end, limit):
    data = b"\n".join(parts) + (b"\n" if end and parts else b"")
    want = data.split(b"\n")
    last = want.pop()  # after the last newline
    expected = [(p, True) for p in want] + ([(last, False)] if last else [])
    got = []
    try:
        for item in lines(io.BytesIO(data), limit):
            got.append(item)
    except LineTooLong:
        assert len(expected[len(got)][0]) > limit
        assert all(len(p) <= limit for p, _ in got)
        return
    assert got == expected and all(len(p) <= limit for p, _ in got)
