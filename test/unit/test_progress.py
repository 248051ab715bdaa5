"""The collection's terminal progress (push_sim.progress): it sums the workers' collector logs,
prints a plain line every period when not on a terminal, with rate and ETA, and stops when the
target is reached."""
import io
import threading

from push_sim.collection import format_duration
from push_sim.progress import done_in, summary, watch

LINE = "[INFO] [1.0] [collector]: pushes {k}/{n} ok of {k} sent; failures: none; resets: none; " \
       "10.0 successful pushes/min\n"


def test_done_is_the_last_line_of_each_log(tmp_path):
    a = tmp_path / "a.log"
    a.write_text(LINE.format(k=3, n=10) + "noise\n" + LINE.format(k=7, n=10))
    assert done_in(a) == 7
    assert done_in(tmp_path / "missing.log") == 0


def test_summary_has_rate_and_eta():
    assert summary(30, 90, 60.0) == "30/90 pushes, 30.0/min, ETA 2:00"
    assert summary(0, 90, 5.0) == "0/90 pushes, 0.0/min"
    assert format_duration(3725) == "1:02:05"


def test_plain_lines_every_period_until_done(tmp_path):
    logs = [tmp_path / "w0.log", tmp_path / "w1.log"]
    for p in logs:
        p.write_text(LINE.format(k=0, n=5))
    now = [0.0]
    out = io.StringIO()
    stop = threading.Event()
    steps = iter([(1, 1), (2, 2), (4, 3), (5, 5)])

    def clock():
        return now[0]

    def advance():  # the workers progress while the watcher waits its second
        try:
            k0, k1 = next(steps)
        except StopIteration:
            return
        logs[0].write_text(LINE.format(k=k0, n=5))
        logs[1].write_text(LINE.format(k=k1, n=5))
        now[0] += 10.0

    class Stop(threading.Event):
        def wait(self, timeout=None):
            advance()
            return False

    done = watch(logs, 10, Stop(), period=10.0, out=out, prefix="collect.sh", tty=False,
                 clock=clock)
    lines = out.getvalue().splitlines()
    assert done == 10
    assert lines[-1].startswith("[collect.sh] 10/10 pushes")
    assert all("/min" in line for line in lines) and len(lines) >= 3
    assert any("ETA" in line for line in lines)
    assert not stop.is_set()
