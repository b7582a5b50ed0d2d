"""The landmark catalog resource and its loader."""

from __future__ import annotations

import copy
import json

import jsonschema
import pytest

from app.core.errors import DocumentError
from app.model.catalog import (
    CATALOG_SCHEMA,
    DEFAULT_CATALOG_PATH,
    REGIONS,
    Catalog,
    Landmark,
    default_catalog,
    load_catalog,
)

REQUIRED_MIDLINE = ["tr", "g", "n", "prn", "sn", "ls", "sto", "li", "sl", "pg", "gn"]
REQUIRED_PAIRS = ["ex", "en", "ps", "pi", "os", "or", "al", "ch", "cph", "zy", "go", "t"]


@pytest.fixture
def shipped_doc():
    with open(DEFAULT_CATALOG_PATH, encoding="utf-8") as f:
        return json.load(f)


def write(tmp_path, doc):
    path = tmp_path / "catalog.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


def test_schema_is_a_valid_schema():
    jsonschema.Draft202012Validator.check_schema(CATALOG_SCHEMA)


def test_default_catalog_loads_with_required_codes():
    cat = load_catalog()
    assert len(cat) >= 36
    for code in REQUIRED_MIDLINE:
        assert code in cat, code
        assert cat[code].side == "midline"
        assert cat.mirror_of(code) is None
    for stem in REQUIRED_PAIRS:
        assert f"{stem}_r" in cat and f"{stem}_l" in cat, stem
    assert ("ac_r" in cat) or ("sbal_r" in cat)
    # eyebrow and cheek handles exist
    assert len(cat.in_region("brow")) >= 6
    assert len(cat.in_region("cheek")) >= 2


def test_mirrors_are_symmetric_and_sides_opposite():
    cat = default_catalog()
    for lm in cat:
        assert lm.region in REGIONS
        assert lm.description.strip() and lm.name.strip()
        if lm.side == "midline":
            assert lm.mirror is None
            assert not lm.code.endswith(("_r", "_l"))
            continue
        partner = cat[lm.mirror]
        assert partner.mirror == lm.code
        assert {lm.side, partner.side} == {"right", "left"}
        assert lm.code.endswith("_r") == (lm.side == "right")


def test_catalog_lookup_and_order():
    cat = default_catalog()
    assert cat.codes[0] == cat[0].code
    assert cat.index(cat.codes[5]) == 5
    assert cat["ex_r"].code == "ex_r"
    assert "nope" not in cat
    with pytest.raises(KeyError, match="nope"):
        cat["nope"]
    with pytest.raises(KeyError):
        cat.mirror_of("nope")
    assert default_catalog() is cat  # cached


def test_default_path_does_not_depend_on_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert len(load_catalog()) == len(default_catalog())


def test_shipped_file_round_trips_through_the_schema(shipped_doc, tmp_path):
    cat = load_catalog(write(tmp_path, shipped_doc))
    assert cat.codes == default_catalog().codes


def _entry(doc, code):
    return next(e for e in doc["landmarks"] if e["code"] == code)


def _index(doc, code):
    return next(i for i, e in enumerate(doc["landmarks"]) if e["code"] == code)


def test_duplicate_code_names_the_second_occurrence(shipped_doc, tmp_path):
    doc = copy.deepcopy(shipped_doc)
    doc["landmarks"].append(copy.deepcopy(_entry(doc, "n")))
    last = len(doc["landmarks"]) - 1
    with pytest.raises(DocumentError) as info:
        load_catalog(write(tmp_path, doc))
    assert info.value.path == f"$.landmarks[{last}].code"
    assert "duplicate" in info.value.problem and "'n'" in info.value.problem
    assert str(tmp_path / "catalog.json") in str(info.value)


@pytest.mark.parametrize(
    ("code", "field", "value", "words"),
    [
        ("ex_r", "mirror", "en_l", "must be 'ex_l'"),
        ("ex_r", "mirror", None, "must be 'ex_l'"),
        ("n", "mirror", "g", "mirror null"),
        ("ex_r", "side", "left", "its code says 'right'"),
        ("n", "side", "right", "its code says 'midline'"),
    ],
)
def test_bad_mirror_or_side_names_the_field(shipped_doc, tmp_path, code, field, value, words):
    doc = copy.deepcopy(shipped_doc)
    _entry(doc, code)[field] = value
    with pytest.raises(DocumentError) as info:
        load_catalog(write(tmp_path, doc))
    assert info.value.path == f"$.landmarks[{_index(doc, code)}].{field}"
    assert words in info.value.problem


def test_mirror_missing_from_catalog(shipped_doc, tmp_path):
    doc = copy.deepcopy(shipped_doc)
    i = _index(doc, "ex_l")
    del doc["landmarks"][i]
    with pytest.raises(DocumentError) as info:
        load_catalog(write(tmp_path, doc))
    assert info.value.path == f"$.landmarks[{_index(doc, 'ex_r')}].mirror"
    assert "not in the catalog" in info.value.problem


def test_asymmetric_mirror(tmp_path):
    def lm(code, side, mirror):
        return dict(code=code, name=code, description="d", side=side, mirror=mirror, region="eye")

    # a_r -> a_l, but a_l -> b_r: the pair is not symmetric, reported at the first of the two
    doc = {
        "format": "expression-cloning/landmark-catalog",
        "version": 1,
        "landmarks": [
            lm("a_r", "right", "a_l"),
            lm("a_l", "left", "b_r"),
            lm("b_r", "right", "b_l"),
            lm("b_l", "left", "b_r"),
        ],
    }
    with pytest.raises(DocumentError) as info:
        load_catalog(write(tmp_path, doc))
    assert info.value.path == "$.landmarks[0].mirror"
    assert "'a_l' names 'b_r'" in info.value.problem


@pytest.mark.parametrize(
    ("mutate", "path"),
    [
        (lambda d: d["landmarks"][2].pop("description"), "$.landmarks[2]"),
        (lambda d: d["landmarks"][3].__setitem__("region", "elbow"), "$.landmarks[3].region"),
        (lambda d: d["landmarks"][0].__setitem__("code", "Ex R"), "$.landmarks[0].code"),
        (lambda d: d.__setitem__("format", "something-else"), "$.format"),
        (lambda d: d.__setitem__("version", 2), "$.version"),
        (lambda d: d.__setitem__("landmarks", []), "$.landmarks"),
    ],
)
def test_structural_errors_name_the_path(shipped_doc, tmp_path, mutate, path):
    doc = copy.deepcopy(shipped_doc)
    mutate(doc)
    with pytest.raises(DocumentError) as info:
        load_catalog(write(tmp_path, doc))
    assert info.value.path == path


def test_newer_version_says_so(shipped_doc, tmp_path):
    doc = copy.deepcopy(shipped_doc)
    doc["version"] = 7
    with pytest.raises(DocumentError, match="newer"):
        load_catalog(write(tmp_path, doc))


def test_unreadable_and_not_json(tmp_path):
    with pytest.raises(DocumentError) as info:
        load_catalog(tmp_path / "missing.json")
    assert info.value.path == "$"
    bad = tmp_path / "bad.json"
    bad.write_text("{not json", encoding="utf-8")
    with pytest.raises(DocumentError, match="not valid JSON"):
        load_catalog(bad)


def test_catalog_built_in_code_obeys_the_same_rules():
    ok = Landmark("x_r", "x", "d", "right", "x_l", "eye")
    with pytest.raises(ValueError, match="not in the catalog"):
        Catalog([ok])
    cat = Catalog([ok, Landmark("x_l", "x", "d", "left", "x_r", "eye")])
    assert cat.mirror_of("x_l") == "x_r"
