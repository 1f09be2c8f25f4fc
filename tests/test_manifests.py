"""content_digest: what an artefact holds, without what the run that made it recorded about itself."""

import json

from holodex_cli.manifests import content_digest, write_manifest


def _artefact(path, kind="index", created="2026-01-01T00:00:00Z", speed=1.0, data=b"abc", **fields):
    path.mkdir()
    (path / "tables").mkdir()
    (path / "tables" / "state.npy").write_bytes(data)
    write_manifest(path, kind, 1, rows=3, provenance={"created": created, "command": "x"},
                   timing={"embed_seconds": speed}, **fields)
    return path


def test_same_content_same_digest_whatever_the_run_recorded(tmp_path):
    a = _artefact(tmp_path / "a")
    b = _artefact(tmp_path / "b", created="2027-05-05T00:00:00Z", speed=9.0)
    assert content_digest(a) == content_digest(b)
    assert len(content_digest(a)) == 64


def test_files_and_manifest_content_count(tmp_path):
    a = _artefact(tmp_path / "a")
    assert content_digest(_artefact(tmp_path / "b", data=b"abd")) != content_digest(a)
    m = json.loads((a / "manifest.json").read_text())
    before = content_digest(a)
    m["rows"] = 4
    (a / "manifest.json").write_text(json.dumps(m))
    assert content_digest(a) != before
    (a / "extra.txt").write_text("x")
    m["rows"] = 3
    (a / "manifest.json").write_text(json.dumps(m))
    assert content_digest(a) != before


def test_per_kind_volatile_fields_and_files(tmp_path):
    def encoder(name, out, speed, curve):
        p = _artefact(tmp_path / name, kind="encoder", config={"out": out, "seed": 0},
                      training={"images_per_s": speed, "final_loss": 1.5})
        (p / "curve.csv").write_text(curve)
        return p

    a, b = encoder("a", "runs/a", 10.0, "1,10.0\n"), encoder("b", "/abs/b", 20.0, "1,20.0\n")
    assert content_digest(a) == content_digest(b)
    c = _artefact(tmp_path / "c", kind="encoder", config={"out": "runs/a", "seed": 1},
                  training={"images_per_s": 10.0, "final_loss": 1.5})
    assert content_digest(c) != content_digest(a)
    # a bundle's torch.export program, and its entry in the manifest's hash list, are left out
    p = _artefact(tmp_path / "p", kind="policy", files={"encoder/encoder.pt2": "1", "index/index.faiss": "2"})
    q = _artefact(tmp_path / "q", kind="policy", files={"encoder/encoder.pt2": "9", "index/index.faiss": "2"})
    assert content_digest(p) == content_digest(q)
    r = _artefact(tmp_path / "r", kind="policy", files={"encoder/encoder.pt2": "1", "index/index.faiss": "3"})
    assert content_digest(r) != content_digest(p)
