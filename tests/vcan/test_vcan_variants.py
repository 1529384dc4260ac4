"""`--tcu float32` and `--tcu fixed` over SocketCAN vcan0 (TCU and PLANT nodes in two
processes): the variant reaches the TCU node's process and runs there as it does on the
in-process virtual bus."""
import numpy as np
import pytest

pytestmark = pytest.mark.vcan
VM_WARM = ["hil.nodes.steps:compile_all", "hil.nodes.steps:compile_float32", "hil.nodes.steps:compile_fixed"]


def test_float32_tcu_over_vcan_is_the_float32_tcu_of_the_virtual_bus():
    from hil.can.bus import parse_bus
    from hil.nodes.runner import run_hil
    from hil.runs.metrics import compute_metrics
    from hil.sim.scenario import load_scenario

    sc = load_scenario("upshift-2-3")
    vcan = run_hil(sc, parse_bus("socketcan:vcan0"), "lockstep", tcu_variant="float32")
    virt = run_hil(sc, parse_bus("virtual"), "lockstep", tcu_variant="float32")
    ref = run_hil(sc, parse_bus("virtual"), "lockstep")
    assert vcan.hil["processes"] == 2
    np.testing.assert_array_equal(vcan.signals["phase"], virt.signals["phase"])
    np.testing.assert_array_equal(vcan.signals["w_e"], virt.signals["w_e"])
    # and it is not the float64 TCU: the commands differ in the last bits
    assert not np.array_equal(vcan.signals["T_c_hat"], ref.signals["T_c_hat"])
    assert compute_metrics(vcan.signals)["all_shifts_completed"]


def test_fixed_point_tcu_over_vcan_is_the_fixed_point_tcu_of_the_virtual_bus():
    """The integer TCU reading and writing the DBC's raws over a kernel CAN socket."""
    from hil.can.bus import parse_bus
    from hil.nodes.runner import run_hil
    from hil.runs.backtoback import compare
    from hil.sim.scenario import load_scenario

    sc = load_scenario("upshift-2-3")
    vcan = run_hil(sc, parse_bus("socketcan:vcan0"), "lockstep", tcu_variant="fixed")
    virt = run_hil(sc, parse_bus("virtual"), "lockstep", tcu_variant="fixed")
    ref = run_hil(sc, parse_bus("virtual"), "lockstep")
    assert vcan.hil["processes"] == 2
    np.testing.assert_array_equal(vcan.signals["phase"], virt.signals["phase"])
    np.testing.assert_array_equal(vcan.signals["T_e_ref"], virt.signals["T_e_ref"])
    assert vcan.tcu_overflows == {"total": 0, "by_signal": {}}
    assert compare(ref.signals, vcan.signals)["broken"] == []
