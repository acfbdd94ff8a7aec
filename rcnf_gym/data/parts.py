"""Resumable collections: one part file per finished job beside the output, merged at the end.

Workers write each finished episode to its own part file (atomically) in ``<out>.parts/``, and
each failure to a ``.failed.json`` record; :func:`done_jobs` reads what is there, so a rerun skips
those jobs and an interrupted collection continues where it stopped. :func:`merge` folds the parts
(and an existing ``<out>``) into ``<out>`` (temp file, then rename), writes
``<out>.failures.json`` and removes the parts.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rcnf_gym.constants import NUM_POINTS
from rcnf_gym.data.episodes import episode_index, write_episode_file
from rcnf_gym.data.jobs import SPLITS, EpisodeJob


def parts_dir_for(out: Path) -> Path:
    """The folder of ``out``'s part files: ``<out>.parts``."""
    return out.with_name(out.name + ".parts")


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``path`` whole or not at all (a hidden temp file beside it, then a rename), so a
    killed collection never leaves a half record that a rerun would read. The temp file's name
    holds the process id, so two processes writing the same path do not trip over each other."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def output_attrs(env_kwargs: dict, extra: dict | None = None) -> dict[str, Any]:
    """The file attributes a collection with ``env_kwargs`` writes (``extra``: e.g. a benchmark's).

    >>> output_attrs({"num_points": 32})["num_points"], output_attrs({})["point_source"]
    (32, 'geometry')
    """
    return {
        "splits": SPLITS,
        "num_points": int(env_kwargs.get("num_points", NUM_POINTS)),
        "point_source": str(env_kwargs.get("point_source", "geometry")),
        "created_with": "rcnf-gym",
        **(extra or {}),
    }


def done_jobs(out: Path) -> tuple[set[str], list[dict]]:
    """Names of jobs already finished (in ``out`` or its parts) and the failure records found."""
    names: set[str] = set()
    if out.is_file():
        names |= set(episode_index(out))
    failures = []
    parts = parts_dir_for(out)
    if parts.is_dir():
        for p in parts.iterdir():
            if p.suffix == ".h5" and not p.name.startswith("."):
                names.add(p.stem)
            elif p.name.endswith(".failed.json"):
                record = json.loads(p.read_text())
                failures.append(record)
                names.add(record["name"])
    if out.is_file() and Path(str(out) + ".failures.json").is_file():
        for record in json.loads(Path(str(out) + ".failures.json").read_text()):
            if record["name"] not in names:
                failures.append(record)
                names.add(record["name"])
    return names, failures


def merge(
    out: Path, jobs: Sequence[EpisodeJob], failures: list[dict], env_kwargs: dict, extra: dict
) -> dict[str, dict]:
    """Fold the part files (and an existing ``out``) into a new ``out``, atomically; drop the parts.

    Returns the anomalies' verified rates over what ``out`` now holds and the episodes left out for
    an unverified outcome, which the file also records (:data:`~rcnf_gym.data.verification.VERIFICATION_ATTR`).
    """
    from rcnf_gym.data.verification import VERIFICATION_ATTR, verification_rates

    parts = parts_dir_for(out)
    sources = sorted(p for p in parts.glob("*.h5") if not p.name.startswith("."))
    if out.is_file():
        sources = [out, *sources]
    kept = {name: attrs for source in sources for name, attrs in episode_index(source).items()}
    unique = {f["name"]: f for f in failures}
    rates = verification_rates(kept.values(), unique.values())
    attrs = output_attrs(env_kwargs, extra)
    if rates:
        attrs[VERIFICATION_ATTR] = json.dumps(rates)
    write_episode_file(out, [], attrs, copy_from=sources)  # reads the old ``out``, then replaces it
    failures = sorted(unique.values(), key=lambda f: f["name"])
    write_text_atomic(Path(str(out) + ".failures.json"), json.dumps(failures, indent=1))
    shutil.rmtree(parts, ignore_errors=True)
    return rates
