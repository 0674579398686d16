"""``benchmarks/overhead_split.py`` refuses non-positive counts with one line and exit code 2."""
from pathlib import Path

import pytest

from tests.test_benchmarks import assert_refused_in_one_line

pytestmark = pytest.mark.slow  # each case starts the script in a subprocess

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "overhead_split.py"


@pytest.mark.parametrize("args, what", [(["--batches", "0"], "--batches"), (["--robot-steps", "-1"], "--robot-steps"),
                                        (["--rounds", "0"], "--rounds")])
def test_the_overhead_split_refuses_non_positive_counts_in_one_line(args, what):
    """A count below one is refused before anything is timed or compiled."""
    assert_refused_in_one_line(SCRIPT, args, what)
