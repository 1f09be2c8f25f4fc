"""The artefact kinds table: each kind's manifest is written and read through it."""

import json

import pytest

from holodex_cli.artefact_kinds import DATASET, KINDS, POLICY, ArtefactKind
from holodex_cli.errors import FormatVersionError, InputError
from holodex_cli.io.inspect import inspect_path
from tests.commands.cli import run

TOY = ArtefactKind("toy", 2, (1, 2), ("rows", "cameras"), "a toy artefact", "make it again")


def test_write_then_read_round_trip(tmp_path):
    written = TOY.write_manifest(tmp_path, rows=3, cameras=["cam_1"], extra={"a": 1})
    assert written == {"kind": "toy", "format_version": 2, "rows": 3, "cameras": ["cam_1"],
                       "extra": {"a": 1}}
    assert TOY.read_manifest(tmp_path) == written


def test_a_writer_must_give_every_field(tmp_path):
    with pytest.raises(ValueError, match="a toy manifest needs cameras"):
        TOY.write_manifest(tmp_path, rows=3)
    assert not (tmp_path / "manifest.json").exists()


def test_a_manifest_missing_a_field_is_refused_with_the_fix(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"kind": "toy", "format_version": 1, "rows": 3}))
    with pytest.raises(InputError, match=r"manifest has no 'cameras'; make it again") as e:
        TOY.read_manifest(tmp_path)
    assert str(tmp_path / "manifest.json") in str(e.value)


def test_wrong_kind_and_unreadable_version(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"kind": "index", "format_version": 1}))
    with pytest.raises(InputError, match="is a holodex 'index', expected a toy"):
        TOY.read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"kind": "toy", "format_version": 3}))
    with pytest.raises(FormatVersionError, match=r"toy format version 3 is not supported .*supported: 1, 2"):
        TOY.read_manifest(tmp_path)


def test_the_table_is_consistent():
    assert set(KINDS) == {"dataset", "encoder", "index", "policy", "sweep", "report", "sim-recording",
                          "peer-policy"}
    for name, kind in KINDS.items():
        assert kind.name == name and kind.format_version in kind.readable and kind.fields
    assert POLICY.readable == (1, 2, 3, 4, 5, 6)  # old bundles stay loadable


def test_a_dataset_manifest_without_its_arrays_is_one_clear_error(tmp_path):
    from holodex_cli.io.dataset import Dataset

    fields = {f: [] for f in DATASET.fields if f != "arrays"}
    (tmp_path / "manifest.json").write_text(json.dumps({"kind": "dataset", "format_version": 1, **fields}))
    with pytest.raises(InputError, match="manifest has no 'arrays'; re-run ingest"):
        Dataset.open(tmp_path)


def test_inspect_names_any_artefact_from_its_manifest(tmp_path, capsys):
    pol = tmp_path / "pol"
    pol.mkdir()
    (pol / "manifest.json").write_text(json.dumps({"kind": "policy", "format_version": 9,
                                                   "provenance": {"command": "holodex export x"}}))
    report = inspect_path(pol)
    assert report["description"].startswith("a policy bundle") and report["readable"] is False
    assert "this release reads 1, 2, 3, 4, 5, 6: re-export the bundle" in report["note"]
    code, out, _ = run(capsys, "inspect", pol, quiet=False)
    assert code == 0 and "a policy bundle a robot loads" in out and "format version 9" in out
    assert "command: holodex export x" in out
    odd = tmp_path / "odd"
    odd.mkdir()
    (odd / "manifest.json").write_text(json.dumps({"kind": "teapot", "format_version": 1}))
    assert "not a kind this release knows" in inspect_path(odd)["note"]
