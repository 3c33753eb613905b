"""numerics: the machine's rounding make-up, and the sentences that trace an identity mismatch to it."""
import json

import numpy as np

from scorelm.numerics import describe, numerics, numerics_note


def test_numerics_names_numpys_simd_targets_blas_and_numba_and_is_json():
    n = numerics()
    assert n["numpy"] == np.__version__
    assert isinstance(n["numpy_simd"], list) and all(isinstance(t, str) for t in n["numpy_simd"])
    assert n["blas"] and n["numba_cpu"]
    assert json.loads(json.dumps(n)) == n


def test_a_mismatch_note_says_whether_the_numerics_differ_or_the_inputs_do():
    here = numerics()
    assert "inputs themselves differ" in numerics_note(dict(here))
    other = {**here, "numpy_simd": ["X86_V4"], "blas": "openblas SkylakeX"}
    note = numerics_note(other)
    assert "other numerics" in note and "X86_V4" in note and "SkylakeX" in note
    assert "no record of the machine" in numerics_note(None)
    assert describe(None) == "machine not recorded"
