"""``holodex rerun ARTEFACT --out NEW``: remake an artefact from the resolved config and the
inputs its manifest saved (the same stage, run with ``--config ARTEFACT``), then compare the
content hashes (``holodex_cli.manifests.content_digest``)."""

from __future__ import annotations

from pathlib import Path

import typer

from holodex_cli.commands._flags import speaks_flags


def register(app: typer.Typer) -> None:
    @app.command("rerun")
    @speaks_flags()
    def rerun(
        ctx: typer.Context,
        artefact: Path = typer.Argument(..., help="Artefact directory to remake: a dataset, encoder, "
                                        "index, VINN policy bundle, sim recording, sweep or report."),
        out: Path = typer.Option(..., "--out", help="Directory to write the new artefact to (nothing "
                                 "is written elsewhere)."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out."),
        check: bool = typer.Option(False, "--check", help="Exit 7 when the content hash differs from "
                                   "the original's."),
        as_json: bool = typer.Option(False, "--json", help="Print the comparison as one JSON document "
                                     "(the stage's own output is hidden)."),
    ) -> None:
        """Remake an artefact from its saved config and inputs into --out; say whether the content hash equals the original's."""
        from holodex_cli.artifacts import content_digest, refuse_output_over_inputs
        from holodex_cli.commands import _ui
        from holodex_cli.errors import IntegrityError, OutputExistsError

        refuse_output_over_inputs(out, [artefact])  # before reading anything: exit 3, then 4
        if out.exists() and not overwrite:
            raise OutputExistsError(out)
        manifest, saved = _artefact(artefact)
        inputs = _inputs(artefact, manifest, saved)
        refuse_output_over_inputs(out, [artefact, *(p for _, p, _ in inputs)])
        if out.exists() and not overwrite:
            raise OutputExistsError(out)
        extra = saved.rerun_options(manifest) if callable(saved.rerun_options) else saved.rerun_options
        argv = [*(p for _, p, opt in inputs if opt is None),
                *(a for _, p, opt in inputs if opt is not None for a in (opt, p)),
                "--config", str(artefact), "--out", str(out), *extra,
                *(["--overwrite"] if overwrite else [])]
        command = " ".join(["holodex", *saved.command, *argv])
        _ui.info(f"rerun: {command}")
        saved_state = dict(_ui._state)
        if as_json:  # the stage's own lines would break the one JSON document on stdout
            _ui._state.update(verbosity=-1, mute_results=True)
        try:
            _invoke(ctx, saved.command, argv)
        finally:
            _ui._state.clear()
            _ui._state.update(saved_state)
        import json

        from holodex_cli.artifacts import MANIFEST

        new_manifest = json.loads((out / MANIFEST).read_text())
        old, new = content_digest(artefact), content_digest(out)
        deterministic = saved.deterministic(manifest) if callable(saved.deterministic) else saved.deterministic
        summary = {"artefact": str(artefact), "out": str(out), "kind": saved.kind, "command": command,
                   "content_sha256": {"original": old, "rerun": new}, "same_content": old == new,
                   "deterministic_stage": bool(deterministic),
                   "changed_inputs": _changed_inputs(manifest, inputs),
                   "changed_versions": _changed_versions(manifest, new_manifest)}
        if as_json:
            _ui.print_json(summary)
        else:
            _ui.result(_verdict(summary))
        if check and old != new:
            raise IntegrityError(f"the rerun's content hash {new[:12]} differs from the original's "
                                 f"{old[:12]} (--check)", path=out)


def _artefact(artefact: Path):
    """(manifest, the Saved table of the stage that made it); InputError for anything else."""
    from holodex_cli.commands._config import SAVED
    from holodex_cli.errors import InputError
    from holodex_cli.manifests import load_manifest

    manifest = load_manifest(artefact)
    kind = manifest.get("kind")
    saved = SAVED.get(kind) if isinstance(kind, str) else None
    if saved is None:
        can = ", ".join(sorted(SAVED))
        raise InputError(f"not a holodex artefact that rerun can remake (kind {kind!r}; it remakes "
                         f"{can})", path=artefact)
    if kind == "policy" and (manifest.get("policy") or {}).get("type") != "vinn":
        raise InputError(f"a {(manifest.get('policy') or {}).get('type')!r} policy bundle (made by "
                         f"ablate --keep-policies, not export); rerun remakes exported VINN bundles",
                         path=artefact)
    return manifest, saved


def _inputs(artefact: Path, manifest: dict, saved) -> list[tuple[str, str, str | None]]:
    from holodex_cli.artifacts import MANIFEST
    from holodex_cli.commands._config import from_manifest
    from holodex_cli.errors import InputError

    from_manifest(artefact / MANIFEST, manifest, saved, " ".join(["holodex", *saved.command]))
    inputs = saved.inputs(manifest)
    if not inputs and saved.inputs_required:
        raise InputError(f"the manifest records no inputs for this {saved.kind}; rerun cannot "
                         f"remake it", path=artefact)
    for role, p, _ in inputs:
        if not Path(p).exists():
            raise InputError(f"its input {role} {p} no longer exists; rerun needs the inputs the "
                             f"{saved.kind} was made from", path=artefact)
    return inputs


def _invoke(ctx: typer.Context, names: tuple[str, ...], argv: list[str]) -> None:
    """Run ``holodex NAMES... ARGV`` inside this process (the global options stay as they are)."""
    root = ctx.find_root()
    parent, command = root, root.command
    for i, name in enumerate(names):
        command = command.get_command(parent, name)
        if i < len(names) - 1:  # a group (sim): a context without parsing its (empty) arguments
            parent = type(root)(command, info_name=name, parent=parent)
    with command.make_context(names[-1], list(argv), parent=parent) as sub:
        command.invoke(sub)


def _changed_inputs(manifest: dict, inputs) -> list[str]:
    """Inputs whose manifest is no longer the one the artefact recorded."""
    from holodex_cli.artifacts import MANIFEST, sha256_file

    recorded = (manifest.get("provenance") or {}).get("inputs") or {}
    changed = []
    for role, p, _ in inputs:
        want = (recorded.get(role) or {}).get("sha256")
        target = Path(p) / MANIFEST if Path(p).is_dir() else Path(p)
        if want and target.is_file() and sha256_file(target) != want:
            changed.append(role)
    return changed


def _changed_versions(old: dict, new: dict) -> dict[str, list]:
    a = (old.get("provenance") or {}).get("versions") or {}
    b = (new.get("provenance") or {}).get("versions") or {}
    return {k: [a.get(k), b.get(k)] for k in sorted(set(a) & set(b)) if a.get(k) != b.get(k)}


def _verdict(s: dict) -> str:
    old, new = s["content_sha256"]["original"], s["content_sha256"]["rerun"]
    head = f"remade {s['artefact']} as {s['out']}: content hash {new[:12]}"
    if s["same_content"]:
        return f"{head} equals the original's (reproduced)"
    why = []
    if s["changed_inputs"]:
        why.append(f"inputs changed since: {', '.join(s['changed_inputs'])}")
    if s["changed_versions"]:
        why.append("versions changed: " + ", ".join(f"{k} {a} -> {b}"
                                                    for k, (a, b) in s["changed_versions"].items()))
    if not s["deterministic_stage"]:
        why.append(f"expected: this {s['kind']} stage is not bit-reproducible")
    elif not why:
        why.append("the stage is deterministic: compare the two manifests")
    return f"{head} differs from the original's {old[:12]} ({'; '.join(why)})"
