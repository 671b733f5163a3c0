"""The committed-run format: a finished run stored small under ``results/<scale>/runs/<tag>/``.

A committed run folder holds ``log.csv``, ``eval/<EVAL_TABLES>.csv`` and ``eval/fps.json`` (its test
at batch size 1), ``best.compact.pt`` (its best weights in float16: ``checkpoint.save_compact``) and
``manifest.json``, written last: the run's key (what it was made with), its key hash and the size
and sha256 of every file. A run whose manifest's key hash is the one its scale gives now and whose
files all match is finished on every machine: nothing trains or tests it again.

The key (``run_key``) is the one definition of a run's identity across machines: its training
settings without the device and the settings that do not change the result (``portable_settings``),
the data's configuration (``data_key``: the generator's settings, or the content fingerprint of a
given set) and the number of test samples.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Mapping

from rgbdvs.fileio import copy_file, write_text

EVAL_TABLES = ("per_sample", "per_class", "by_condition", "summary")
COMPACT_NAME, MANIFEST, MANIFEST_FORMAT = "best.compact.pt", "manifest.json", "rgbdvs-committed-run-1"
# training settings that change nothing in the result, or bind a run to one machine
UNBOUND_SETTINGS = ("progress", "num_workers", "device")


class CommittedRunError(ValueError):
    """A committed run folder whose manifest is missing or cannot be read: the run can be neither
    taken as done nor silently left out of what reads the committed runs."""


def key_hash(obj: Any) -> str:
    """16 hex digits of the sha256 of ``obj`` as sorted JSON: the hash every key of the package uses."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def data_key(scale, set_name: str, fingerprint: str | None = None) -> dict[str, Any]:
    """What a set's samples are made from: the generator's settings of ``scale`` (a ``Scale``), or
    ``fingerprint``, the content of a given set (``validate.fingerprint_dataset``)."""
    if fingerprint is not None:
        return {"set": set_name, "fingerprint": fingerprint}
    key = {"set": set_name, "sizes": scale.sizes, "seed": scale.data_seed, "image_size": scale.image_size}
    if scale.dvs_source != "linear":  # the default stays implicit: the keys of ci and medium have none
        key["dvs_source"] = scale.dvs_source
    changed = scale.generator_settings().non_default_fields()
    changed.pop("dvs_source", None)
    if changed:  # only where the scale changes the generator (the darker-night scales)
        key["degradation"] = changed
    return key


def portable(config) -> dict[str, Any]:
    """The settings of a ``TrainConfig`` that bind its run on every machine."""
    return {k: v for k, v in config.to_dict().items() if k not in UNBOUND_SETTINGS}


def portable_settings(scale, model: str, seed: int, precision: str) -> dict[str, Any]:
    """A run's training settings that bind it on every machine (``Scale.train_config``)."""
    return portable(scale.train_config(model, seed, precision=precision))


def key_of(settings: Mapping[str, Any], scale, set_name: str, fingerprint: str | None = None) -> dict[str, Any]:
    """A run's key from its portable training ``settings``, its set and ``scale``'s test size."""
    return {"train": dict(settings), "data": data_key(scale, set_name, fingerprint), "eval_samples": scale.eval_samples}


def run_key(scale, tag, precision: str, *, fingerprint: str | None = None) -> dict[str, Any]:
    """What a committed run of ``tag`` (a ``RunTag``) on ``scale`` must have been made with."""
    return key_of(portable_settings(scale, tag.model, tag.seed, precision), scale, tag.set, fingerprint)


def committed_files() -> list[str]:
    """The files of a committed run folder that its manifest lists, the manifest aside."""
    return ["log.csv", COMPACT_NAME, *(f"eval/{name}.csv" for name in EVAL_TABLES), "eval/fps.json"]


def read_manifest(folder: Path) -> dict[str, Any] | None:
    """``folder``'s manifest; None where the run has no folder. A folder without a readable one raises."""
    folder = Path(folder)
    path = folder / MANIFEST
    if not folder.exists():
        return None
    how = f"restore it from git (git checkout -- {folder}) or remove the folder to train the run again"
    if not path.is_file():
        raise CommittedRunError(f"committed run folder {folder} has no {MANIFEST} (deleted, or its commit "
                                f"was interrupted); {how}")
    try:
        manifest = json.loads(path.read_text())
        if not isinstance(manifest["files"], dict) or not isinstance(manifest["key_hash"], str):
            raise TypeError("files or key_hash of the wrong type")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CommittedRunError(f"committed run folder {folder}: {path} is unreadable ({str(exc)[:200]}); "
                                f"{how}") from None
    return manifest


def key_differences(then: Any, now: Any, prefix: str = "") -> list[str]:
    """The fields (dotted paths) in which a recorded key differs from ``now``, as JSON has them."""
    if isinstance(then, dict) and isinstance(now, dict):
        return [d for k in sorted(set(then) | set(now))
                for d in key_differences(then.get(k, "(absent)"), now.get(k, "(absent)"), f"{prefix}{k}.")]
    return [] if then == now else [f"{prefix[:-1]}: committed {then!r:.60}, here {now!r:.60}"]


def check(folder: Path, key: Mapping[str, Any]) -> tuple[dict[str, Any] | None, str | None]:
    """(manifest, None) when ``folder`` holds a committed run of ``key`` whose files all match its
    manifest; (None, why not) otherwise; (None, None) where there is no such folder."""
    from rgbdvs.checkpoint import sha256_of

    folder = Path(folder)
    manifest = read_manifest(folder)
    if manifest is None:
        return None, None
    files, path = manifest["files"], folder / MANIFEST
    if manifest["key_hash"] != key_hash(key):
        fields = key_differences(manifest.get("key"), json.loads(json.dumps(key, default=str)))
        return None, (f"{folder} is of another configuration: "
                      + ("; ".join(fields[:4]) or f"key {manifest['key_hash']}, here {key_hash(key)}"))
    for name in committed_files():
        f = folder / name
        if name not in files or not f.is_file() or sha256_of(f) != files[name].get("sha256"):
            return None, f"{f} is missing or does not match {path}"
    return manifest, None


def write(folder: Path, tag, *, run_dir: Path, eval_dir: Path, key: Mapping[str, Any],
          committed_on: Mapping[str, Any], segments: list | None = None) -> dict[str, Any]:
    """Store the finished run of ``run_dir`` (``best.pt``, ``log.csv``) and its evaluation in
    ``eval_dir`` as ``tag``'s committed form in ``folder``; the manifest last, atomically."""
    import pandas as pd

    from rgbdvs.checkpoint import load_checkpoint, save_compact, sha256_of

    folder, run_dir, eval_dir = Path(folder), Path(run_dir), Path(eval_dir)
    (folder / MANIFEST).unlink(missing_ok=True)  # the files change below: no manifest may vouch for a mix
    best = load_checkpoint(run_dir / "best.pt")
    log = pd.read_csv(run_dir / "log.csv")
    save_compact(best, folder / COMPACT_NAME, metadata={"tag": str(tag), "source": str(run_dir / "best.pt")})
    copy_file(run_dir / "log.csv", folder / "log.csv")
    for name in [*(f"{t}.csv" for t in EVAL_TABLES), "fps.json"]:
        copy_file(eval_dir / name, folder / "eval" / name)
    files = {name: {"size": (folder / name).stat().st_size, "sha256": sha256_of(folder / name)}
             for name in committed_files()}
    manifest = {"format": MANIFEST_FORMAT, "tag": str(tag), "finished": True, "epochs": len(log),
                "best_epoch": int(best["epoch"]), "best_val_tm": float(best["val_tm"]),
                "key_hash": key_hash(key), "key": dict(key), "files": files, "committed_on": dict(committed_on)}
    if segments:
        manifest["segments"] = segments
    write_text(folder / MANIFEST, json.dumps(manifest, indent=1, default=str))
    return manifest


def publish(folder: Path, tag, results: Path) -> None:
    """Copy a committed run's log and evaluation to where the aggregates read them:
    ``results/<scale>/logs/<tag>.csv`` and ``results/<scale>/eval/<tag>_<table>``."""
    folder, results = Path(folder), Path(results)
    copy_file(folder / "log.csv", results / "logs" / f"{tag}.csv")
    for name in [*(f"{t}.csv" for t in EVAL_TABLES), "fps.json"]:
        copy_file(folder / "eval" / name, results / "eval" / f"{tag}_{name}")


def committed_on(device: str, precision: str) -> dict[str, Any]:
    """The machine that finished a run (and, for bf16, which kernels computed it there:
    ``precision.bf16_kernels``); informative only, in no key."""
    from rgbdvs.evaluate import device_description
    from rgbdvs.precision import bf16_kernels

    return {"device": device_description(device), "precision": precision,
            "bf16_kernels": bf16_kernels(device) if precision == "bf16" else None}
