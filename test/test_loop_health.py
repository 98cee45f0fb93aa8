"""The loop's health over the last second: periods, misses, state ages, and the one warning."""
import pytest

from trajectory_ik.core import ResponseEstimate
from trajectory_ik.ros.ik_controller.loop_health import LoopHealth

DT = 0.001


def ticks(health, times, age=0.002):
    for t in times:
        health.commanded(t, age)


def test_a_steady_loop_misses_nothing_and_says_nothing():
    health = LoopHealth(DT)
    ticks(health, [k * DT for k in range(3000)])
    figures = health.figures()
    assert figures['missed_periods_last_s'] == '0'
    assert float(figures['command_period_p99_ms']) == pytest.approx(1.0)
    assert float(figures['command_period_max_ms']) == pytest.approx(1.0)
    assert float(figures['state_age_ms']) == pytest.approx(2.0)
    assert figures['measured_delay_ms'] == '' and figures['measured_lag_ms'] == ''
    assert health.warning() is None


def test_missed_periods_count_over_the_last_second_only_and_warn_once():
    health = LoopHealth(DT)
    times = [k * DT for k in range(500)]
    times += [times[-1] + 0.005]                       # 4 periods skipped
    times += [times[-1] + (k + 1) * DT for k in range(300)]
    times += [times[-1] + 0.010]                       # 9 more
    ticks(health, times)
    assert health.missed() == 13
    assert health.missed_share() > 0.01
    assert 'missed 13' in health.warning()
    assert health.warning() is None                    # once
    assert float(health.figures()['command_period_max_ms']) == pytest.approx(10.0)
    # A second later the misses have left the window.
    ticks(health, [times[-1] + (k + 1) * DT for k in range(1100)])
    assert health.missed() == 0
    assert float(health.figures()['command_period_max_ms']) == pytest.approx(1.0)


def test_the_measured_delay_and_lag_and_the_lead_are_shown():
    health = LoopHealth(DT)
    ticks(health, [0.0, DT, 2 * DT], age=0.0035)
    figures = health.figures(ResponseEstimate(0.002, 0.01, 0.999), lead=0.0031)
    assert figures['measured_delay_ms'] == '2.000' and figures['measured_lag_ms'] == '10.000'
    assert figures['lead_ms'] == '3.100' and figures['state_age_max_ms'] == '3.500'
    assert figures['measured_joint_lags_ms'] == ''   # the joints lag alike
    apart = health.figures(ResponseEstimate(0.002, 0.015, 0.999, (0.015, 0.0133, 0.008)), 0.0)
    assert apart['measured_joint_lags_ms'] == '15.000, 13.300, 8.000'


def test_time_going_back_starts_the_window_afresh():
    health = LoopHealth(DT)
    ticks(health, [k * DT for k in range(10)] + [0.0, DT])
    assert health.figures()['command_period_max_ms'] == '1.000'
    assert health.missed() == 0
