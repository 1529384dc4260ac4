"""hil.runs.timeline: a shift's stretches cover it exactly, in the order the phases run."""
import re

import pytest

from hil.runs.metrics import scenario_metrics
from hil.runs.timeline import main, timeline_markdown
from hil.sim.cosim import simulate
from hil.sim.scenario import load_scenario


def test_the_stretches_of_an_upshift_add_up_to_its_duration_in_phase_order(capsys):
    sc = load_scenario("upshift-2-3")
    sig = simulate(sc).signals
    sh = scenario_metrics(sc, sig)["shifts"][0]
    table = timeline_markdown(sig, sh, 0.001)
    rows = [r.split("|")[1:4] for r in table.splitlines()[2:-1]]
    names = [r[0].strip() for r in rows]
    assert names == ["fade", "release", "sync", "approach", "to first torque", "inertia phase", "landing"]
    starts, lengths = [int(r[1]) for r in rows], [int(r[2]) for r in rows]
    assert starts[0] == 0 and all(s + n == s2 for s, n, s2 in zip(starts, lengths, starts[1:]))
    assert sum(lengths) == round(sh["duration_s"] * 1000)
    assert re.search(rf"\*\*{round(sh['duration_s'] * 1000)}\*\*", table)
    assert main(["upshift-2-3"]) == 0 and table in capsys.readouterr().out


@pytest.mark.parametrize("argv,msg", [(["no-such-scenario"], "no such file"),
                                      (["upshift-2-3", "--shift", "1"], "--shift 1: the run has shifts 0..0")])
def test_bad_arguments_fail_with_one_line(argv, msg, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1
