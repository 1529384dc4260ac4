"""The one allocation probe: the compiled steps allocate nothing. The plant's step and reset,
the TCU's step and reset, and every entry point a node calls (hil.nodes.steps), each with all it
calls (the frame codec, the plant, driver and TCU steps: their IR is linked in)."""
from __future__ import annotations

import json

from tests.fresh_compile import probe


# numba cannot inspect code loaded from its cache: compiled afresh (tests/fresh_compile.py;
# ~1 min: the plant and the TCU too)
@probe("""
    import json, numpy as np
    from blocks.jit import njit
    from hil.can.dbc import load_dbc
    from hil.can import framecodec as fc
    from hil.nodes import steps
    from hil.sim.rig import build_plant_side, build_tcu_side
    from hil.sim.scenario import load_scenario
    from hil.sim.signals import SIGNALS_DTYPE
    from controller.tcu import make_tcu_params, new_tcu_records, tcu_reset, tcu_step
    from plant.plant import make_plant_params, new_plant_records, plant_reset, plant_step

    def allocations(dispatcher):
        # every compiled signature's LLVM IR, callees included (they are linked in)
        return sum(ir.count("NRT_MemInfo_alloc") for ir in dispatcher.inspect_llvm().values())

    @njit
    def makes_an_array(n):
        return np.zeros(n).sum()

    @njit
    def calls_a_function_that_makes_an_array(n):
        return makes_an_array(n) + 1.0

    makes_an_array(3)
    calls_a_function_that_makes_an_array(3)
    pp = make_plant_params()
    pdw, pu, py = new_plant_records()
    plant_reset(pp, pdw, py, 2, 300.0, 300.0, 300.0 / pp["i_tot"][2], 9.0, 50.0)
    plant_step(pp, pdw, pu, py)
    tp = make_tcu_params()
    tdw, tu, ty = new_tcu_records()
    tcu_reset(tp, tdw, ty, 2)
    tcu_step(tp, tdw, tu, ty)
    s = load_scenario("upshift-2-3")
    m = load_dbc()
    pst = steps.plant_node_state(m, build_plant_side(s), 20)
    tst = steps.tcu_node_state(m, build_tcu_side(s))
    sig = np.zeros(20, SIGNALS_DTYPE)
    steps.plant_node_begin(pst)
    steps.plant_node_rx(pst, 0, 0)
    steps.plant_node_tick(pst, 0, 0, 1, sig, np.zeros(20, np.int64))
    steps.tcu_node_rx(tst, 0)
    steps.tcu_node_tick(tst, 0, np.zeros(4, steps.LOG_DTYPE))
    tab = tst[0]["tx_tab"][0]
    tx = tst[0]["tx"][0]
    rx = tst[0]["rx"][0]
    fc.tx_frame(tab, tx)
    fc.rx_check(tab, rx, tx["data"], 8, 0)
    fc.rx_valid(tab, rx, 0)
    fc.rx_fault_flags(rx)
    out = {f.__name__: allocations(f) for f in (
        plant_step, plant_reset, tcu_step, tcu_reset, steps.plant_node_begin, steps.plant_node_rx, steps.plant_node_tick, steps.tcu_node_rx, steps.tcu_node_tick,
        fc.tx_frame, fc.rx_check, fc.rx_valid, fc.rx_fault_flags)}
    out["zeros"] = allocations(makes_an_array)
    out["zeros_in_callee"] = allocations(calls_a_function_that_makes_an_array)
    out["ir_chars"] = sum(len(ir) for ir in steps.plant_node_tick.inspect_llvm().values())
    # a step's IR holds its callees: the scan sees what they allocate too
    out["tcu_step_callees"] = sum(ir.count("law_closing") for ir in tcu_step.inspect_llvm().values())
    print(json.dumps(out))
""")
def test_the_steps_and_every_compiled_node_entry_point_allocate_nothing(fresh_compile):
    counts = json.loads(fresh_compile.stdout.strip().splitlines()[-1])
    assert counts.pop("ir_chars") > 10_000  # real IR, not the placeholder of cached code
    assert counts.pop("tcu_step_callees") > 0
    # the scan can fail: it finds np.zeros, also inside a callee
    assert counts.pop("zeros") > 0
    assert counts.pop("zeros_in_callee") > 0
    assert counts == dict.fromkeys(counts, 0), counts
