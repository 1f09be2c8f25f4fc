"""Every command with an --out refuses an existing one (exit 4) before it reads its inputs,
not after its work (issue 29: build-index embedded every frame first)."""

import pytest

from holodex_cli.errors import EXIT_EXISTS
from tests.commands.cli import run


@pytest.fixture
def garbage(tmp_path):
    """Inputs that exist but are no artefact: a command that read them first would exit 2."""
    made = {}
    for name in ("src", "ds", "enc", "idx", "s0", "s1", "sweep", "artefact"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "junk.txt").write_text("not an artefact\n")
        made[name] = tmp_path / name
    return made


COMMANDS = {
    "ingest": lambda g, out: ["ingest", g["src"], "--out", out],
    "train-encoder": lambda g, out: ["train-encoder", g["ds"], "--out", out],
    "build-index": lambda g, out: ["build-index", g["ds"], "--encoder", g["enc"], "--out", out],
    "export": lambda g, out: ["export", g["idx"], "--out", out],
    "export-dataset": lambda g, out: ["export-dataset", g["ds"], "--format", "lerobot", "--out", out],
    "ablate --merge": lambda g, out: ["ablate", "--merge", g["s0"], g["s1"], "--out", out],
    "report": lambda g, out: ["report", g["sweep"], "--out", out],
    "sim record": lambda g, out: ["sim", "record", "--task", "spin", "-n", "1", "--out", out],
    "rerun": lambda g, out: ["rerun", g["artefact"], "--out", out],
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_an_existing_out_is_refused_before_the_inputs_are_read(command, garbage, tmp_path, capsys,
                                                               monkeypatch):
    import holodex_cli.io.dataset as dataset

    def no_reading(*args, **kwargs):
        raise AssertionError("read an input before checking --out")

    monkeypatch.setattr(dataset.Dataset, "open", classmethod(no_reading))
    out = tmp_path / "existing"
    out.mkdir()
    (out / "keep.txt").write_text("mine\n")
    code, stdout, err = run(capsys, *COMMANDS[command](garbage, out))
    assert code == EXIT_EXISTS, err
    assert "already exists" in err and "--overwrite" in err and "Traceback" not in err
    assert (out / "keep.txt").read_text() == "mine\n" and stdout == ""


def test_build_index_refuses_an_existing_out_before_embedding(tmp_path, monkeypatch):
    """The library too (a Python caller): nothing opened, nothing embedded."""
    from holodex_cli.errors import OutputExistsError
    from holodex_cli.knn import build

    monkeypatch.setattr(build, "embed_dataset", lambda *a, **k: pytest.fail("embedded"))
    monkeypatch.setattr(build.Dataset, "open", classmethod(lambda *a, **k: pytest.fail("opened")))
    (tmp_path / "idx").mkdir()
    with pytest.raises(OutputExistsError, match="already exists"):
        build.build_index(tmp_path / "ds", tmp_path / "enc", tmp_path / "idx")
    build.check_new_output(tmp_path / "idx", overwrite=True)  # --overwrite: on to the work
