"""One progress style (hexapod.progress.Bar): a tqdm bar on a terminal, nothing otherwise."""

import io

from hexapod.progress import Bar


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_the_bar_shows_done_total_rate_and_failures_on_a_terminal():
    out = _Tty()
    with Bar(3, "run", "sweep x", stream=out) as bar:
        for k in range(3):
            bar.update(failed=k)
    text = out.getvalue()
    assert "sweep x" in text and "3/3" in text and "failed=2" in text and "run/s" in text


def test_simulated_seconds_show_the_real_time_factor():
    out = _Tty()
    with Bar(4.0, "s", "paper_motor_ankle", simulated=True, stream=out) as bar:
        bar.to(1.5)
        bar.to(4.0)
    text = out.getvalue()
    assert "4.00/4 s simulated" in text and "s/s" in text and "100%" in text


def test_quiet_off_a_terminal_and_with_quiet():
    for stream, enabled in ((io.StringIO(), True), (_Tty(), False)):
        with Bar(3, "run", "x", enabled=enabled, stream=stream) as bar:
            bar.update(failed=1)
        assert stream.getvalue() == ""
