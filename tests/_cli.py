"""What the tests of the ``mgrs`` command line share: a small scenario, a recorder around the
real ``Plant.step``, and the one-line error check.

``scenario_file`` and ``steps`` are fixtures: a test module imports them by name.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import pytest

from mgrs_fmu.cli import commands as cli
from models.plant import Plant

__all__ = ["MGRS", "REAL_STEP", "SMALL", "StepRecorder", "error_line", "run_simulate", "scenario_file", "steps"]

MGRS = [sys.executable, "-m", "mgrs_fmu.cli"]
REAL_STEP = Plant.step

# A small, fast scenario: 0.35 s at the default 1 kHz in 0.1 s chunks, six sensors, a test
# mass to l = 20; everything else is the paper's configuration (motion, noise, anti-alias).
SMALL = """\
[testmass]
l_max = 20

[sensors]
layout = "octahedral"
count = 6

[simulation]
duration = 0.35
seed = 4
chunk_duration = 0.1
"""


@pytest.fixture
def scenario_file(tmp_path) -> Path:
    path = tmp_path / "run.toml"
    path.write_text(SMALL)
    return path


class StepRecorder:
    """The sizes the command line asks the real ``Plant.step`` for; optionally a real
    signal raised right after a given call, as if it had arrived during that chunk."""

    def __init__(self) -> None:
        self.sizes: list[int] = []
        self.signal_after: tuple[int, int] | None = None  # (call number, signal)


@pytest.fixture
def steps(monkeypatch) -> StepRecorder:
    """Wrap the real ``Plant.step``: record each size, then call the real method."""
    record = StepRecorder()
    def step(self, n_samples, **kwargs):
        record.sizes.append(n_samples)
        chunk = REAL_STEP(self, n_samples, **kwargs)
        if record.signal_after is not None and len(record.sizes) == record.signal_after[0]:
            signum = record.signal_after[1]
            # A signal without a Python handler would end pytest itself: fail instead.
            handler = signal.getsignal(signum)
            assert callable(handler), f"no Python handler for {signal.Signals(signum).name}: {handler!r}"
            signal.raise_signal(signum)  # the handler runs here and raises KeyboardInterrupt
        return chunk

    monkeypatch.setattr(Plant, "step", step)
    return record


def error_line(stderr: str) -> str:
    """The single line a user error prints; fail on anything more."""
    assert "Traceback" not in stderr
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("mgrs: error: ")
    return lines[0]


def run_simulate(scenario: Path, out: Path, *extra: str) -> int:
    """``mgrs simulate SCENARIO -o OUT EXTRA...`` in this process; its exit status."""
    return cli.main(["simulate", str(scenario), "-o", str(out), *extra])
