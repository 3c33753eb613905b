"""Beyond the paper: late fusion of two directional readouts, computed from their stored records.

SCORE's readout and the encoder-free raw readout (``methods/raw_readout.py``) score a window alike:
the cosines between its healthy-relative mean representation and the four source fault directions
(the paper's eq. 5), values in [-1, 1], one per fault in the order ``classes`` (1-4), decided by argmax
with no Healthy output. SCORE reads the encoder's 128-d frame embeddings, the raw readout the
standardised tokens the encoder reads. Their late fusion scores a window by the mean of the two cosine
vectors and decides by its argmax.

Nothing is fitted and nothing is chosen: the weights are equal by construction, so the fusion reads
the target recording no more than its two parts do (their fits are source-only, the protocol's). It is
computed from the records of the two parts' jobs (same held-out capture, seed, profile and windows at
every horizon), so it costs no fit; a fused record's ``n_params`` is the sum of its parts' inference
coefficients (both are needed at inference).

:data:`FUSIONS` names the pairs fused: full SCORE with the raw readout of all coordinates, and the
physical-only variant with the raw readout of the same 54 descriptor coordinates.

:func:`fused_label_records` does the same for the label-budget jobs (same fold, seed, profile, budget
and stored resample): both parts' readouts are then fitted on the same labelled source windows, so the
fused label curve asks whether the fusion keeps what each part does with few labels. A budget both
parts skipped (too few source windows) stays a skip of the fused row.
"""
from __future__ import annotations

import numpy as np

from ..errors import DataError

__all__ = ["FUSIONS", "fusion_label", "fuse_pair", "fused_records", "fused_label_records", "job_key", "label_job_key",
           "all_window_records"]

#: (encoder model, encoder-free readout on the same input coordinates), by method label
FUSIONS = (("score", "raw_readout"),
           ("score[variant=physical_only]", "raw_readout[variant=physical_only]"))

#: the per-window fields of a record's horizon that must agree between the parts (compared where both
#: records hold them) and that the fused record keeps from its first part
_WINDOW_FIELDS = ("recording", "start_index", "true")


def fusion_label(first: str, second: str) -> str:
    """The fused row's method label, e.g. 'score+raw_readout'."""
    return f"{first}+{second}"


def job_key(r: dict) -> tuple[str, int, str]:
    """A record's (held-out capture, seed, profile): what two methods' records are paired on."""
    return r["job"]["target"], int(r["job"]["seed"]), r["job"]["profile"]


def all_window_records(records: list[dict]) -> list[dict]:
    """The done all-window primary records with horizons (label-budget, gap and skipped jobs left out)."""
    return [r for r in records if r["job"]["experiment"] == "primary" and r["job"]["budget"] is None
            and "horizons" in r]


def fuse_pair(first: dict, second: dict) -> dict:
    """One fused record from two done primary records of the same job (fold, seed, profile).

    Every horizon both hold with per-window scores is fused: scores (n_windows, 4) averaged, ``pred``
    their argmax mapped to ``classes``; so are the source windows' scores where both records kept them
    (the selective-prediction threshold's). Raises DataError naming both records' keys when they do not describe the same windows
    (recordings, start indices, true labels) or the same classes, since a fused score over different
    windows would mean nothing.
    """
    names = f"fusion of {first.get('key', first['method_label'])} and {second.get('key', second['method_label'])}"
    if list(first["classes"]) != list(second["classes"]):
        raise DataError(names, f"classes differ ({first['classes']} vs {second['classes']})")
    classes = np.asarray(first["classes"])
    horizons = {}
    for h in sorted(set(first["horizons"]) & set(second["horizons"]), key=int):
        block = _fuse_block(first["horizons"][h], second["horizons"][h], classes, names, f"{h}-frame")
        if block is not None:
            horizons[h] = block
    extra = {}
    if "source_windows" in first and "source_windows" in second:      # the selective-prediction threshold's windows
        block = _fuse_block(first["source_windows"], second["source_windows"], classes, names, "source")
        if block is not None:
            extra["source_windows"] = block
    label = fusion_label(first["method_label"], second["method_label"])
    n = [first.get("n_params"), second.get("n_params")]
    return {"job": {**first["job"], "method": label, "overrides": []}, "key": f"{first.get('key')}+{second.get('key')}",
            "method_label": label, "classes": list(first["classes"]), "horizons": horizons, "done": True,
            "n_params": sum(n) if all(n) else None, "fused_from": [first.get("key"), second.get("key")], **extra}


def _fuse_block(a: dict, b: dict, classes: np.ndarray, names: str, what: str) -> dict | None:
    """The fused windows of two records' blocks of per-window scores (a horizon, or the source windows):
    their window fields, the mean scores and its argmax; None when either block kept no scores."""
    if "scores" not in a or "scores" not in b:       # a block kept without per-window scores
        return None
    for f in _WINDOW_FIELDS:
        if f not in a or f not in b:             # records written before the field was stored
            continue
        if list(a[f]) != list(b[f]):
            raise DataError(names, f"the {what} windows differ in `{f}`; expected the same windows of "
                                   f"the same held-out capture")
    sa, sb = np.asarray(a["scores"], float), np.asarray(b["scores"], float)
    if sa.shape != sb.shape or (sa.size and sa.shape[1] != len(classes)):
        raise DataError(names, f"{what} scores of shapes {sa.shape} and {sb.shape}; expected "
                               f"(windows, {len(classes)}) both")
    fused = (sa + sb) / 2
    pred = classes[fused.argmax(axis=1)] if fused.size else np.zeros(0, int)
    return {**{f: list(a[f]) for f in _WINDOW_FIELDS if f in a}, "scores": fused.tolist(), "pred": pred.tolist()}


def label_job_key(r: dict) -> tuple:
    """A label-budget record's (held-out capture, seed, profile, budget, resample)."""
    j = r["job"]
    return j["target"], int(j["seed"]), j["profile"], j["budget"], int(j["resample"])


def _fuse_matching(records: list[dict], fusions, key) -> list[dict]:
    """Fused records of the pairs in ``fusions`` over ``records`` matched by ``key``; both parts' skips of a job
    give one fused skip."""
    out = []
    for first, second in fusions:
        others = {key(r): r for r in records if r["method_label"] == second}
        for r in records:
            other = others.get(key(r)) if r["method_label"] == first else None
            if other is None:
                continue
            if "skipped" in r and "skipped" in other:
                label = fusion_label(first, second)
                out.append({"job": {**r["job"], "method": label, "overrides": []}, "method_label": label,
                            "key": f"{r.get('key')}+{other.get('key')}", "done": True, "skipped": r["skipped"]})
            elif "horizons" in r and "horizons" in other:
                fused = fuse_pair(r, other)
                if fused["horizons"]:                   # pairs without per-window scores fuse nothing
                    out.append(fused)
    return out


def fused_records(records: list[dict], fusions=FUSIONS) -> list[dict]:
    """The fused records of every job that both parts of a pair in ``fusions`` completed
    (:func:`all_window_records`)."""
    return _fuse_matching(all_window_records(records), fusions, job_key)


def fused_label_records(records: list[dict], fusions=FUSIONS) -> list[dict]:
    """The fused label-budget records (experiment ``labels``) of every job both parts of a pair ran,
    matched by :func:`label_job_key`; a job both skipped gives a fused skip."""
    lab = [r for r in records if r["job"]["experiment"] == "labels" and r["job"]["budget"] is not None
           and ("horizons" in r or "skipped" in r)]
    return _fuse_matching(lab, fusions, label_job_key)
