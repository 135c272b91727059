"""Tests of an interrupted ``mgrs`` command (mgrs_fmu.cli.interrupts): Ctrl-C and SIGTERM exit 130
with an earlier output untouched and no temporary file left, whenever the signal lands (in a
chunk, while the command still imports its modules, in a callback that drops exceptions).

A test that signals a real child process first waits for the child to say it reached the
point the signal is meant for (a line on its stdout, printed by a test-only hook in the
child's script), never for a time: a loaded machine makes these tests slower, not wrong.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import weakref

import pytest
from _cli import REAL_STEP, SMALL, run_simulate, scenario_file, steps  # noqa: F401 (fixtures)
from _processes import GUARD, wait_for_line

from mgrs_fmu.cli import commands as cli
from mgrs_fmu.io import read_sensor_data
from models.plant import Plant
from models.scenario import scenario_from_dict
from models.scenario_toml import load_scenario


# ----------------------------------------------------------------------------- in a chunk
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_interrupt_exits_130_and_leaves_previous_output(signum, steps, scenario_file, tmp_path, capsys, request):
    if signum == signal.SIGINT and signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        # Started as a background job without job control, this process inherited SIGINT
        # ignored (as POSIX shells do): Ctrl-C at a terminal means Python's default handler.
        previous = signal.signal(signal.SIGINT, signal.default_int_handler)
        request.addfinalizer(lambda: signal.signal(signal.SIGINT, previous))
    out = tmp_path / "data.h5"
    out.write_bytes(b"previous run")
    steps.signal_after = (3, signum)  # a real signal to this process after the third chunk
    sigterm_handler = signal.getsignal(signal.SIGTERM)
    assert run_simulate(scenario_file, out) == 130
    assert steps.sizes == [100, 100, 100]
    assert capsys.readouterr().err == "mgrs: interrupted\n"
    assert out.read_bytes() == b"previous run"
    assert sorted(os.listdir(tmp_path)) == ["data.h5", "run.toml"]  # temporary file removed
    assert signal.getsignal(signal.SIGTERM) is sigterm_handler  # the writer's handler is gone


_REPORTING_WRITES = """
import sys
from mgrs_fmu.cli.commands import main
from mgrs_fmu.io import SensorDataWriter

append = SensorDataWriter.append
written = []


def reporting_append(self, *args, **kwargs):  # test-only: say when three chunks are in the file
    append(self, *args, **kwargs)
    written.append(True)
    if len(written) == 3:
        print("three chunks written", flush=True)


SensorDataWriter.append = reporting_append
sys.exit(main(sys.argv[1:]))
"""


def _communicate(child: subprocess.Popen, signum: int) -> str:
    """Signal ``child`` and return its stderr once it ends; fail if it does not end."""
    child.send_signal(signum)
    try:
        return child.communicate(timeout=GUARD)[1]
    except subprocess.TimeoutExpired:
        child.kill()
        stderr = child.communicate()[1]
        pytest.fail(f"still running {GUARD:g} s after {signal.Signals(signum).name}; stderr:\n{stderr}")


def test_sigterm_to_a_running_process_exits_130(tmp_path):
    # End to end in a real process: SIGTERM while it writes a long run, once three chunks are
    # in the temporary file.
    scenario = tmp_path / "long.toml"
    scenario.write_text(SMALL)
    out = tmp_path / "data.h5"
    out.write_bytes(b"previous run")
    child = subprocess.Popen(
        [sys.executable, "-c", _REPORTING_WRITES, "simulate", str(scenario), "-o", str(out), "--duration", "1e5"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        wait_for_line(child, "three chunks written")
        assert [name for name in os.listdir(tmp_path) if name.endswith(".part")], os.listdir(tmp_path)
        stderr = _communicate(child, signal.SIGTERM)
    finally:
        child.kill()
        child.wait()
    assert child.returncode == 130, stderr
    assert stderr == "mgrs: interrupted\n"
    assert out.read_bytes() == b"previous run"
    assert sorted(os.listdir(tmp_path)) == ["data.h5", "long.toml"]


def test_a_killed_writers_part_file_is_removed_by_the_next_run(scenario_file, tmp_path, capsys):
    """A SIGKILLed run leaves its hidden ``.NAME.PID.TOKEN.part``; the next run writing the
    same output removes it (its writer no longer runs) and writes the output whole."""
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    out = tmp_path / "data.h5"
    part = tmp_path / f".data.h5.{int(dead.stdout)}.5eed0123.part"
    part.write_bytes(b"half a run")
    assert cli.main(["-q", "simulate", str(scenario_file), "-o", str(out)]) == 0
    assert not part.exists()
    assert sorted(os.listdir(tmp_path)) == ["data.h5", "run.toml"]
    whole = REAL_STEP(Plant(load_scenario(scenario_file)), 350)
    assert read_sensor_data(out).z.tobytes() == whole.z.tobytes()


# ----------------------------------------------------------------------------- in a callback
def test_a_lost_interrupt_is_raised_at_the_next_progress_call(request, capsys):
    """Python drops an exception raised inside a callback whose exceptions it ignores (an
    h5py clean-up): a Ctrl-C lost that way once let ``mgrs simulate`` run to its end. The
    command's handler also records the signal, and its progress callbacks raise it."""
    from mgrs_fmu.cli.interrupts import checked, signalled, signals_interrupt

    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # a background job: as at a terminal
        previous = signal.signal(signal.SIGINT, signal.default_int_handler)
        request.addfinalizer(lambda: signal.signal(signal.SIGINT, previous))
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    updates = []
    with signals_interrupt():
        assert signal.getsignal(signal.SIGTERM) not in (before[signal.SIGTERM], signal.SIG_DFL)
        checked(updates.append)(1)
        # the signal arrives in a weakref callback, as in h5py's clean-up: the handler's
        # KeyboardInterrupt is dropped there, and not printed
        class Held:
            pass

        held = Held()
        ref = weakref.ref(held, lambda _: signal.raise_signal(signal.SIGTERM))
        del held
        assert ref() is None and signalled()
        assert "Exception ignored" not in capsys.readouterr().err
        with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
            checked(updates.append)(5)
        assert updates == [1]  # the progress update after the signal did not happen
    assert not signalled()
    assert {s: signal.getsignal(s) for s in before} == before  # the command's handlers are gone


def test_sigint_ignored_stays_ignored_under_the_command():
    from mgrs_fmu.cli.interrupts import signals_interrupt

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with signals_interrupt():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)


# ----------------------------------------------------------------------------- while importing
_HELD_AT = """
import signal, sys, time

event, target = sys.argv[1:3]
held = []


def hold(name, args):  # test-only: stop the command at (event, target) until the test's signal
    if (name == event and not held and str(args[0]) == target
            and signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL):  # the command's handlers are up
        held.append(target)
        print("held", flush=True)
        while True:
            time.sleep(0.01)  # the signal's handler raises here; the sleep only paces the wait


sys.addaudithook(hold)
from mgrs_fmu.cli.commands import main

sys.exit(main(sys.argv[3:]))
"""


def test_a_ctrl_c_while_the_command_still_imports_is_exit_130(tmp_path):
    """SIGINT or SIGTERM while ``mgrs estimate`` imports its modules (h5py for the data file,
    the estimators) or just after (as it opens its input): 'mgrs: interrupted', exit 130, no
    traceback and no output file, wherever it lands. The child's audit hook holds the
    command at the import or open named and says so; the test signals it then."""
    from mgrs_fmu.runs.simulate import simulate_to_file

    data = tmp_path / "data.h5"
    simulate_to_file(scenario_from_dict({"simulation": {"duration": 2.0}}), data)
    for event, target, signum in (("import", "h5py", signal.SIGINT), ("import", "estimators.factory", signal.SIGTERM),
                                  ("open", str(data), signal.SIGINT)):
        out = tmp_path / f"est-{event}-{signum}.h5"
        run = subprocess.Popen([sys.executable, "-c", _HELD_AT, event, target, "estimate", str(data), "-o", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        try:
            wait_for_line(run, "held")
            err = _communicate(run, signum)
        finally:
            run.kill()
            run.wait()
        assert run.returncode == 130, (event, target, signum, err[-2000:])
        assert err.strip().splitlines()[-1] == "mgrs: interrupted" and "Traceback" not in err, (target, err)
        assert not out.exists()
