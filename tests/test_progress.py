"""Progress on stderr: tqdm's bar (count and time left) on a terminal, never with --quiet, and the stage's closing
line always; the long commands show one."""
import io
import time

import pytest

from twin.core.progress import Progress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def quiet_restored():
    yield
    Progress.quiet = Progress.silent = False


def test_a_terminal_gets_a_bar_with_count_and_time_left(quiet_restored):
    out = Terminal()
    bar = Progress("design: targets", 10, stream=out)
    for k in range(1, 4):
        time.sleep(0.25)  # the bar redraws at most every 0.2 s
        bar(k)
    bar.done("3 covered")
    text = out.getvalue()
    assert "3/10" in text and "<" in text  # tqdm's [elapsed<remaining]
    assert text.rstrip().endswith(" s: 3 covered") and "design: targets              done in " in text


def test_a_pipe_and_quiet_get_only_the_closing_line(quiet_restored):
    pipe = io.StringIO()
    Progress("scan: targets", 5, stream=pipe)(5)
    assert pipe.getvalue() == ""
    Progress.quiet = True
    out = Terminal()
    bar = Progress("scan: targets", 5, stream=out)
    bar(5)
    bar.done()
    assert out.getvalue().startswith("scan: targets") and "5/5" not in out.getvalue()


def test_the_long_commands_report_their_stages(tmp_path, quiet_restored):
    from magtwin.cli import main

    err = io.StringIO()
    import contextlib

    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        assert main(["design", "--field-mT", "5", "--step-deg", "45", "--workers", "1"]) == 0
        assert main(["scan", "--step-deg", "45", "--workers", "1", "--quiet"]) == 0
    assert "design: targets" in err.getvalue() and "scan: targets" in err.getvalue()


def test_a_stage_without_a_count_shows_its_seconds(quiet_restored):
    from twin.core.progress import working

    out = Terminal()
    import twin.core.progress as progress

    original = progress.Progress.__init__

    def on_terminal(self, stage, total=1, stream=None):
        original(self, stage, total, stream=out)

    progress.Progress.__init__ = on_terminal
    try:
        with working("calibrate fit: whole bench", refresh_s=0.05):
            time.sleep(1.3)
    finally:
        progress.Progress.__init__ = original
    text = out.getvalue()
    assert "calibrate fit: whole bench" in text and "1s" in text and "done in 1." in text


@pytest.mark.parametrize("argv, stage", [
    (["collisions", "--step-deg", "45"], "collisions: targets"),
    (["ramp", "--steps", "3"], "ramp: steps"),
    (["run", "PLAN", "--robot", "sim", "--out", "RUN"], "run: waypoints"),
])
def test_the_commands_that_take_seconds_report_a_stage_and_json_is_left_alone(tmp_path, plan3, quiet_restored,
                                                                              argv, stage):
    """Issue 35, item 2: ``scene build``, ``run``, ``collisions``, ``ramp``, ``workspace`` said nothing while they
    worked. Each names its stage (a bar with count, rate and time left on a terminal); with --json nothing but the
    JSON is written."""
    import contextlib

    from magtwin.cli import main

    argv = [a.replace("PLAN", str(plan3.save(tmp_path / "plan.json"))).replace("RUN", str(tmp_path / "run"))
            for a in argv]
    for extra, says in (([], True), (["--json"], False)):
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            assert main([*argv, *extra]) == 0
        assert (stage in err.getvalue()) is says, err.getvalue()
        if "--out" in argv:
            argv[argv.index("--out") + 1] += "_json"


def test_the_command_line_in_process_leaves_the_progress_settings_as_it_found_them(quiet_restored, capsys):
    from magtwin.cli import main

    assert main(["info", "--json", "--quiet"]) == 0
    assert Progress.quiet is False and Progress.silent is False
