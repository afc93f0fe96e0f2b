"""Why training stops early: the signal noted, the time budget, the agreed code; the warning of
a run that would take days; the resume command printed."""

import signal

from cpast_method.cpast_methods import cpast, cpast_fast
from cpast_method.neus_w_methods import neus_w
from cpast_studio.engine.early_stop import TIME_BUDGET, StepClock, StopConditions, describe_stop, resume_command, slow_run_warning
from cpast_studio.utils.stop_signals import DeferredStop


def test_the_budget_keeps_room_for_one_more_step_and_the_save():
    stop = StopConditions(DeferredStop(), max_runtime_seconds=100.0, started=0.0)
    assert stop.code(seconds_per_step=2.0, save_seconds=3.0, steps_left=10, now=94.0) == 0  # ends at 99
    assert stop.code(seconds_per_step=2.0, save_seconds=3.0, steps_left=10, now=96.0) == TIME_BUDGET  # would end at 101
    assert stop.code(seconds_per_step=2.0, save_seconds=3.0, steps_left=0, now=96.0) == 0  # finished: the mesh comes
    assert StopConditions(DeferredStop(), None, 0.0).code(2.0, 3.0, 10, now=1e9) == 0  # no budget


def test_a_signal_outranks_the_budget():
    signals = DeferredStop()
    signals.signum = signal.SIGTERM
    stop = StopConditions(signals, max_runtime_seconds=1.0, started=0.0)
    assert stop.code(1.0, 1.0, steps_left=10, now=50.0) == 143
    assert (describe_stop(143), describe_stop(130), describe_stop(TIME_BUDGET)) == ("SIGTERM", "SIGINT", "the time budget (--max-runtime)")


def test_the_step_clock_leaves_out_the_first_step():
    clock = StepClock()
    for now in (10.0, 11.0, 13.0, 15.0):  # the first step ended at 10 s after a slow warm-up
        clock.step_done(now)
    assert clock.timed_steps == 3 and clock.seconds_per_step == 5.0 / 3


def test_a_run_of_days_on_a_cpu_names_the_fast_variant():
    warning = slow_run_warning(31.0, 99_995, "cpu", "cpast", "cpast-fast")
    assert "99,995 steps left take about 36 days" in warning and "ns-train cpast-fast is its variant for a CPU" in warning
    assert "--max-num-iterations" in slow_run_warning(31.0, 99_995, "cuda", "cpast", "cpast-fast")
    assert slow_run_warning(0.3, 1195, "cpu", "cpast-fast", None) is None  # six minutes: nothing to say


def test_the_gpu_sized_methods_name_their_cpu_variants():
    assert cpast.config.faster_method == "cpast-fast" and neus_w.config.faster_method == "neus-w-fast"
    assert cpast_fast.config.faster_method is None


def test_the_resume_command_replaces_load_flags_by_resume():
    argv = ["/venv/bin/ns-train", "cpast-fast", "--data", "my scene/", "--load-dir", "old/nerfstudio_models",
            "--load-step=40", "--resume", "--max-num-iterations", "900"]
    assert resume_command(argv) == "ns-train cpast-fast --data 'my scene/' --max-num-iterations 900 --resume"
