"""Messages in words: counted nouns ("1 episode"), articles ("an encoder"), and -q keeping the
result line (issue 29)."""

import pytest

from holodex_cli.words import article, count, plural
from tests.commands.cli import run
from tests.io.recordings import Cam, Spec, write_recording


@pytest.mark.parametrize("n, word, text", [
    (1, "episode", "1 episode"), (2, "episode", "2 episodes"), (0, "frame", "0 frames"),
    (1, "BC training", "1 BC training"), (3, "embedding pass", "3 embedding passes"),
    (2, "policy", "2 policies"), (2, "index", "2 indexes"), (2, "spin episode", "2 spin episodes"),
])
def test_count(n, word, text):
    assert count(n, word) == text


def test_plural_and_article():
    assert [plural(w) for w in ("cell", "day", "box")] == ["cells", "days", "boxes"]
    assert [article(w) for w in ("encoder", "index", "policy", "dataset", "ablation sweep")] == [
        "an encoder", "an index", "a policy", "a dataset", "an ablation sweep"]


def test_wrong_kind_of_artefact_reads_an_encoder(tmp_path):
    from holodex_cli.errors import InputError
    from holodex_cli.manifests import read_manifest, write_json

    write_json(tmp_path / "manifest.json", {"kind": "dataset", "format_version": 1})
    with pytest.raises(InputError, match="is a holodex 'dataset', expected an encoder$"):
        read_manifest(tmp_path, "encoder", (1,))


def test_quiet_hides_progress_and_notes_not_the_result(tmp_path, capsys):
    rec = write_recording(tmp_path / "ep_0.mcap", Spec(cams=[Cam(rate=10)], duration=2.0))
    code, out, err = run(capsys, "ingest", rec, "--out", tmp_path / "ds", quiet=True)
    assert code == 0 and err == ""
    assert out.startswith("ingested 1 episode, ") and " frames (cameras: " in out
    assert "1 episodes" not in out and "episode(s)" not in out
