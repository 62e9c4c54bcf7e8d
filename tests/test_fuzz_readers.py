"""Hypothesis fuzz of the file readers (issue 17): BVH, ASF, AMC, strike sidecars, body maps and
the character library, from small generated files and the heads of real CMU files, mutated by
truncation, byte flips, huge header values, deep nesting and non-UTF-8 bytes. Every case must
raise only the reader's documented error type and stay within the memory bound.

The seeds, mutations and checks are :mod:`vrfighter.bench.bench_fuzz`'s (its ``run_campaign`` is
the long campaign); here the budget is bounded (``max_examples`` per reader, about 20 s in all).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import find_mocap_dir
from vrfighter.bench.bench_fuzz import check_case, mutate, targets

TARGETS = targets(find_mocap_dir())
EXAMPLES = {"bvh": 120, "asf": 80, "amc": 200, "sidecar": 100, "body_map": 100, "characters": 100}


@pytest.fixture(scope="module")
def scratch():
    with tempfile.TemporaryDirectory(prefix="vrfighter-fuzz-") as tmp:
        yield Path(tmp)


def _fuzz(name: str):
    target = TARGETS[name]

    @settings(max_examples=EXAMPLES[name], deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
    @given(seed=st.sampled_from(target.seeds), rng=st.randoms(use_true_random=False),
           n=st.integers(1, 4))
    def test(scratch, seed, rng, n):
        data = mutate(seed, rng, n)
        problem = check_case(target, data, scratch)
        assert problem is None, f"{name}: {problem}; input starts {data[:300]!r}"

    test.__name__ = f"test_fuzzed_{name}_raises_only_its_error_within_the_memory_bound"
    return test


test_fuzzed_bvh = _fuzz("bvh")
test_fuzzed_asf = _fuzz("asf")
test_fuzzed_amc = _fuzz("amc")
test_fuzzed_sidecar = _fuzz("sidecar")
test_fuzzed_body_map = _fuzz("body_map")
test_fuzzed_characters = _fuzz("characters")


def test_campaign_reports_cases_rate_and_failures():
    from vrfighter.bench.bench_fuzz import run_campaign

    result = run_campaign(1.0, data_dir=None)
    assert result["cases"] > 0 and result["cases_per_s"] > 0
    assert set(result["by_target"]) == set(TARGETS)
    assert result["failures"] == []
