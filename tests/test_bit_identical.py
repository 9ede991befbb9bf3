"""A short beam walk gives the same trajectory and the same logged QPs, bit for bit, as the code the
stored fingerprint was made with (``tests/data/bit_identical_fingerprint.json``, produced before the
performance work; regenerate it with ``python tests/bit_identical_support.py`` only for an intended
change, and say so in the commit)."""

from __future__ import annotations

import json

import pytest

from bit_identical_support import CASES, FINGERPRINT_PATH, fingerprint


@pytest.mark.parametrize("scenario,formulation,duration_s", CASES)
def test_beam_walk_bit_identical(scenario: str, formulation: str, duration_s: float) -> None:
    stored = json.loads(FINGERPRINT_PATH.read_text())["cases"][f"{scenario}/{formulation}/{duration_s}"]
    now = fingerprint(scenario, formulation, duration_s)
    assert now["n_qps"] == stored["n_qps"]
    first_diff = next((i for i, (a, b) in enumerate(zip(now["qps"], stored["qps"])) if a != b), None)
    assert first_diff is None, f"logged QP of MPC step {first_diff} differs from the stored fingerprint"
    changed = sorted(k for k in stored["trace"] if now["trace"].get(k) != stored["trace"][k])
    assert not changed, f"trace arrays differ from the stored fingerprint: {changed}"
    assert now["final_base_pos_m"] == stored["final_base_pos_m"]
    assert now["survived"] == stored["survived"]
