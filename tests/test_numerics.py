"""numerics: the machine's rounding make-up, and the sentences that trace an identity mismatch to it."""
import json
import os
import subprocess
import sys

import numpy as np

from scorelm.numerics import avx2_environment, describe, numerics, numerics_note


def test_numerics_names_numpys_simd_targets_blas_and_numba_and_is_json():
    n = numerics()
    assert n["numpy"] == np.__version__
    assert isinstance(n["numpy_simd"], list) and all(isinstance(t, str) for t in n["numpy_simd"])
    assert n["blas"] and n["numba_cpu"]
    assert json.loads(json.dumps(n)) == n


def test_a_mismatch_note_says_whether_the_numerics_differ_or_the_inputs_do():
    here = numerics()
    assert "inputs themselves differ" in numerics_note(dict(here))
    older = {k: v for k, v in here.items() if k != "numba_avx512"}       # records from before the field
    assert "inputs themselves differ" in numerics_note(older)
    other = {**here, "numpy_simd": ["X86_V4"], "blas": "openblas SkylakeX"}
    note = numerics_note(other)
    assert "other numerics" in note and "X86_V4" in note and "SkylakeX" in note
    assert "no record of the machine" in numerics_note(None)
    assert describe(None) == "machine not recorded"


def _fake_host(monkeypatch, name: str, features: str) -> None:
    from llvmlite import binding

    class _Features:
        def flatten(self):
            return features

    monkeypatch.setattr(binding, "get_host_cpu_name", lambda: name)
    monkeypatch.setattr(binding, "get_host_cpu_features", lambda: _Features())


def test_the_avx2_environment_turns_every_avx512_feature_off_and_keeps_the_rest(monkeypatch):
    _fake_host(monkeypatch, "znver4", "+avx2,+fma,+avx512f,+avx512bw,-avx512fp16,+amx-tile,+avx10.1,+sse4.2")
    env = avx2_environment()
    assert env["NUMBA_CPU_NAME"] == "znver3" and env["OPENBLAS_CORETYPE"] == "Haswell"
    assert env["NUMBA_CPU_FEATURES"].split(",") == ["+avx2", "+fma", "-avx512f", "-avx512bw", "-avx512fp16",
                                                     "-amx-tile", "-avx10.1", "+sse4.2"]
    assert "X86_V4" in env["NPY_DISABLE_CPU_FEATURES"].split() and "X86_V3" not in env["NPY_DISABLE_CPU_FEATURES"]
    _fake_host(monkeypatch, "sapphirerapids", "+avx2,+avx512f")
    assert avx2_environment()["NUMBA_CPU_NAME"] == "haswell"


def test_a_machine_without_avx512_needs_no_environment(monkeypatch):
    _fake_host(monkeypatch, "znver3", "+avx2,+fma,-avx512f,-avx512bw")
    assert avx2_environment() == {}


def test_numerics_report_numbas_target_as_set_by_its_environment():
    env = {**os.environ, "NUMBA_CPU_NAME": "haswell", "NUMBA_CPU_FEATURES": "+avx2,+fma,-avx512f"}
    out = subprocess.run([sys.executable, "-c", "import json; from scorelm.numerics import numerics; "
                          "print(json.dumps(numerics()))"], env=env, capture_output=True, text=True, check=True)
    n = json.loads(out.stdout)
    assert n["numba_cpu"] == "haswell" and n["numba_avx512"] is False
    assert "numba haswell (no AVX-512)" in describe(n)


def test_the_held_environment_gives_avx2_numerics_in_a_new_process():
    env = avx2_environment()
    if not env:                                        # an AVX2 machine: nothing to hold
        assert numerics()["numba_avx512"] is False
        return
    out = subprocess.run([sys.executable, "-c", "import json; from scorelm.numerics import numerics; "
                          "print(json.dumps(numerics()))"], env={**os.environ, **env},
                         capture_output=True, text=True, check=True)
    n = json.loads(out.stdout)
    assert not any(t.startswith(("X86_V4", "AVX512")) for t in n["numpy_simd"])
    assert n["blas"].endswith("Haswell") and n["numba_avx512"] is False
