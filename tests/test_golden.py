"""Golden regression: short closed-loop traces must not drift (tests/golden/regenerate.py rewrites them)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent / "golden"))
from regenerate import CASES, HERE, golden_trace


@pytest.mark.parametrize("name", list(CASES))
def test_trace_matches_golden(name):
    with np.load(HERE / f"{name}.npz") as golden:
        trace = golden_trace(*CASES[name])
        for key in golden.files:
            # 1e-6 absorbs libm differences between machines, far below any behavioural change
            np.testing.assert_allclose(trace[key], golden[key], rtol=0, atol=1e-6, err_msg=f"{name}: {key}")
