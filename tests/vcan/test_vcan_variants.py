"""`--tcu fixed` over SocketCAN vcan0 (TCU and PLANT nodes in two processes): the variant
reaches the TCU node's process and runs there as it does on the in-process virtual bus,
reading and writing the DBC's raws. The fixed-point TCU is the variant whose frames take
another path (raw integers); float32 crosses the process boundary as float64 does, which
tests/nodes/test_hil_processes.py checks over udp_multicast (every two-process run costs a
minute or two under emulation)."""
import numpy as np
import pytest

pytestmark = pytest.mark.vcan
VM_WARM = ["hil.nodes.steps:compile_all", "hil.nodes.steps:compile_fixed"]


@pytest.fixture(scope="module")
def reference():
    """The float64 TCU's run on the virtual bus (everything runs ~15x slower in the VM: once)."""
    from hil.can.bus import parse_bus
    from hil.nodes.runner import run_hil
    from hil.sim.scenario import load_scenario

    return run_hil(load_scenario("upshift-2-3"), parse_bus("virtual"), "lockstep")


@pytest.mark.parametrize("variant", ["fixed"])
def test_a_tcu_variant_over_vcan_is_that_variant_on_the_virtual_bus(variant, reference):
    from hil.can.bus import parse_bus
    from hil.nodes.runner import run_hil
    from hil.formats.backtoback import compare
    from hil.runs.metrics import compute_metrics
    from hil.sim.scenario import load_scenario

    sc = load_scenario("upshift-2-3")
    vcan = run_hil(sc, parse_bus("socketcan:vcan0"), "lockstep", tcu_variant=variant)
    virt = run_hil(sc, parse_bus("virtual"), "lockstep", tcu_variant=variant)
    ref = reference
    assert vcan.hil["processes"] == 2
    for col in ("phase", "w_e", "T_e_ref"):
        np.testing.assert_array_equal(vcan.signals[col], virt.signals[col])
    # and it is not the float64 TCU: the commands differ in the last bits, within issue 9's bounds
    assert not np.array_equal(vcan.signals["T_c_hat"], ref.signals["T_c_hat"])
    assert compute_metrics(vcan.signals)["all_shifts_completed"]
    assert compare(ref.signals, vcan.signals)["broken"] == []
    assert vcan.tcu_overflows == ({"total": 0, "by_signal": {}} if variant == "fixed" else None)
