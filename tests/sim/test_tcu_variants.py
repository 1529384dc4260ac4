"""The float32 and the fixed-point TCU against the float64 reference, closed loop on the float64
plant, in every built-in scenario and over a sample of the envelope campaign (issue 9's bounds,
hil.formats.backtoback).

Some of these closed loops are ill-conditioned: a sensor-noise-driven lock-up detection or a
launch decision on a threshold turns a perturbation of 1e-7 into whole ticks. That is measured
here, not assumed: the float64 TCU whose parameters alone are perturbed at float32's resolution
(rounded through float32, and scaled by 1 +- 2^-24 with two sign patterns: relative changes
below 6e-8) is run three times, and the largest distance from the reference is the scenario's
floor.
The fixed-point TCU's floor is measured the same way at int32's resolution too (parameters
rounded onto their Q formats' grids, and scaled by 1 +- 2^-31), and it is judged on the larger
of the two (FLOORS). The rule: every bound holds within (bound + 2 x floor); the runs where a
variant exceeds even that are listed in KNOWN_OVER with what they measured (docs/controller.md
section 10). The fixed-point TCU must also never saturate (zero overflows in every run)."""
from __future__ import annotations

import zlib

import numpy as np
import pytest

from hil.formats.backtoback import JERK_REL_TOL, PHASE_TICKS, REL_TOL, SLIP_ACC_TOL, compare
from hil.campaigns.design import design_columns, noise_seeds
from hil.campaigns.spec import load_campaign
from hil.campaigns.variants import variant_scenario
from hil.sim.cosim import run_rig
from hil.sim.rig import build_rig
from hil.sim.scenario import builtin_names, load_scenario

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: every TCU variant's closed loops over the built-ins

BOUNDS = {"transition_ticks_max": PHASE_TICKS, "duration_rel": REL_TOL, "energy_rel": REL_TOL,
          "slip_accel_abs_rad_s2": SLIP_ACC_TOL, "jerk_rel": JERK_REL_TOL}
N_CAMPAIGN = 18  # two variants of each of the envelope's nine bases

# measured (commit of this file) where a variant is beyond bound + 2 x floor: {run: {metric: ceiling}}
KNOWN_OVER = {"float32": {
    "envelope-6": {"energy_rel": 0.045},              # 0.0413 (floor 0.0012): its lock-up a few ticks later
}, "fixed": {
    "robust-launch-hill": {"slip_accel_abs_rad_s2": 5.2},  # 4.71 (floor 0.06)
    "envelope-4": {"slip_accel_abs_rad_s2": 5.3},     # 4.85 (floor 0.006)
    "envelope-16": {"transition_ticks_max": 11},      # its lock-up 10 ticks from float64's (floor 2)
    "envelope-17": {"slip_accel_abs_rad_s2": 1.4},    # 1.20 (floor 0.015)
}}
# measured: the runs of the 36 that meet every bound outright
MIN_CLEAN = {"float32": 32, "fixed": 27}
VARIANTS = tuple(KNOWN_OVER)
# the resolutions whose floors judge a variant: a fixed-point value's relative resolution is
# 2^-31 at the top of its format's range and coarser below it (a value at 1/128 of its range
# has float32's 2^-24), so the fixed-point TCU is judged on the larger of the two floors
FLOORS = {"float32": ("float32",), "fixed": ("float32", "fixed")}


def _campaign_scenarios():
    c = load_campaign("envelope")
    cols = design_columns(c)
    seeds = noise_seeds(c.seed, 0, N_CAMPAIGN)
    return {f"envelope-{i}": variant_scenario(c, i % len(c.bases), {k: v[i] for k, v in cols.items()}, int(seeds[i]), i)
            for i in range(N_CAMPAIGN)}


# a variant's resolution, relative to a value at full scale: float32's 24-bit significand, an
# int32's 31 bits (a parameter's Q format holds its range in them)
REL_LSB = {"float32": 2.0 ** -24, "fixed": 2.0 ** -31}


def _floats(p):
    return [n for n in p.dtype.names if p.dtype.fields[n][0].base == np.float64]


def _perturbed_run(sc, how, variant):
    """The float64 TCU with only its float parameters perturbed at `variant`'s resolution:
    rounded into its storage (`how` None: controller.variants.round_parameters, as `amt-hil
    sweep --round-params` does) or scaled by 1 +- REL_LSB with signs drawn from seed `how`."""
    if how is None:
        return run_rig(build_rig(sc, round_params=variant)).signals
    rig = build_rig(sc)
    p = rig.tcu.tcu_p
    for n in _floats(p):
        # each parameter's signs from (seed, its name): a parameter added to the table leaves
        # every other one's draw as it was
        rng = np.random.default_rng([how, zlib.crc32(n.encode())])
        v = np.asarray(p[n])
        p[n] = v * (1.0 + REL_LSB[variant] * rng.choice([-1.0, 1.0], size=v.shape))
    return run_rig(rig).signals


PERTURBATIONS = (None, 1, 2, 3, 4)


def _floor(ref, sc, variant) -> dict:
    """The scenario's conditioning at `variant`'s resolution: the largest distance of a perturbed
    float64 run from the reference, per metric, over PERTURBATIONS; `broken` if any of them
    breaks a bound."""
    runs = [compare(ref, _perturbed_run(sc, how, variant)) for how in PERTURBATIONS]
    out = {k: max(r[k] for r in runs) for k in BOUNDS}
    out["broken"] = [b for r in runs for b in r["broken"]]
    out["transitions_beyond"] = sorted({t for r in runs for t in r["transitions_beyond"]})
    return out


def run_all():
    """{run: {"float32": float32 vs float64, "fixed": fixed point vs float64, "floor": {variant:
    the run's conditioning floor at its resolution}, "overflows": the fixed-point TCU's
    saturating stores}}."""
    from controller.fixedrecords import overflow_counts

    scenarios = {n: load_scenario(n) for n in builtin_names()} | _campaign_scenarios()
    out = {}
    for name, sc in scenarios.items():
        ref = run_rig(build_rig(sc)).signals
        r = {"floor": {v: _floor(ref, sc, v) for v in REL_LSB}}
        for v in VARIANTS:
            rig = build_rig(sc, tcu_variant=v)
            r[v] = compare(ref, run_rig(rig).signals)
        ts = rig.tcu
        r["overflows"] = overflow_counts({"dw": ts.tcu_dw, "u": ts.tcu_u, "y": ts.tcu_y})
        out[name] = r
    return out


@pytest.fixture(scope="module")
def results():
    return run_all()


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_variant_takes_the_same_phases_and_shifts_as_float64_everywhere(results, variant):
    assert len(results) == len(builtin_names()) + N_CAMPAIGN
    for name, r in results.items():
        c = r[variant]
        assert c["phase_sequence_equal"], name
        assert not [b for b in c["broken"] if "shifts in the reference" in b or "in the reference," in b], name


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_variant_meets_the_bounds_within_each_scenarios_own_conditioning(results, variant):
    over = {}
    for name, r in results.items():
        c = r[variant]
        floor = {k: max(r["floor"][f][k] for f in FLOORS[variant]) for k in BOUNDS}
        for key, bound in BOUNDS.items():
            if c[key] > bound + 2.0 * floor[key]:
                over.setdefault(name, {})[key] = c[key]
    known = KNOWN_OVER[variant]
    for name, metrics in over.items():
        assert name in known, f"{name}: {variant} beyond bound + 2 x floor: {metrics}"
        for key, v in metrics.items():
            assert key in known[name] and v <= known[name][key], f"{name}: {key} = {v}"
    # the bounds hold outright in most runs, the nominal built-ins among them; but the
    # fixed-point launch, whose lock-up slip acceleration is 1.045 rad/s^2 from float64's, and
    # the float64 TCU's own with its parameters rounded onto the fixed-point grid 1.05
    clean = [n for n, r in results.items() if not r[variant]["broken"]]
    nominal = {"upshift-2-3", "downshift-5-4", "launch", "upshift-2-3-high-wear", "robust-kiss"}
    assert nominal <= set(clean)
    assert len(clean) >= MIN_CLEAN[variant], sorted(set(results) - set(clean))


def test_the_fixed_point_tcu_never_saturates_in_the_sample(results):
    assert {n: r["overflows"]["total"] for n, r in results.items() if r["overflows"]["total"]} == {}


def test_some_runs_are_ill_conditioned_for_any_arithmetic(results):
    """The float64 reference itself, with parameters perturbed by 6e-8, breaks the bounds there
    (measured: 8 of the 36 runs, robust-downshift and seven envelope samples; each moves its
    lock-up)."""
    floor_broken = {n for n, r in results.items() if r["floor"]["float32"]["broken"]}
    assert {"robust-downshift", "envelope-5", "envelope-7", "envelope-16"} <= floor_broken
    assert len(floor_broken) >= 8, sorted(floor_broken)
    c, f = results["envelope-5"]["float32"], results["envelope-5"]["floor"]["float32"]
    assert "SLIPPING_CLOSING->ENGAGED" in c["transitions_beyond"] and "SLIPPING_CLOSING->ENGAGED" in f["transitions_beyond"]


def test_the_one_decision_that_moves_by_more_than_a_tick_is_the_lock_up(results):
    """Of every phase transition in the sample, only the lock-up's (SLIPPING_CLOSING -> ENGAGED)
    lands more than a tick from float64's, in both variants and in the floors: it waits for the
    slip's plan to reach zero, which it does at the landing's last few rad/s^2 (r_end plus the
    tail), so plans a few 1e-3 rad/s apart lock up ticks apart (docs/controller.md 10.2). The
    requests, the opening, the synchronization, the go-to-slipping and the neutral all land
    within one tick, everywhere."""
    moved: dict[str, set] = {}
    for name, r in results.items():
        for who, c in (*((v, r[v]) for v in VARIANTS), *((f"{f} floor", r["floor"][f]) for f in REL_LSB)):
            for t in c["transitions_beyond"]:
                moved.setdefault(t, set()).add(f"{name} ({who})")
    assert set(moved) == {"SLIPPING_CLOSING->ENGAGED"}, moved
    # and it does move: in both variants and in the float32-resolution floor
    assert {w.split(" (")[1] for w in moved["SLIPPING_CLOSING->ENGAGED"]} >= {"float32)", "fixed)", "float32 floor)"}


# The same runs with the rig's sensors read at 1/100 of their CAN signals' resolution: the
# resolutions of the built-in campaign made for number-format proofs (its one-level factors).
FINE_CAMPAIGN = "envelope-fine-sensors"
# measured (commit of this file): the runs that still miss a bound outright at the fine
# resolutions (on the CAN resolutions 4 runs for float32, 9 for fixed point)
KNOWN_FINE = {"float32": {"envelope-7", "envelope-15"},
              "fixed": {"robust-estimate", "robust-launch-hill", "envelope-4", "envelope-5", "envelope-7", "envelope-9",
                        "envelope-13", "envelope-15", "envelope-16", "envelope-17"}}


def _fine_overrides() -> dict:
    c = load_campaign(FINE_CAMPAIGN)
    out = {f.key.removeprefix("plant."): f.levels[0] for f in c.factors if f.key.startswith("plant.res_")}
    assert len(out) == 5 and all(len(f.levels) == 1 for f in c.factors if f.key.startswith("plant.res_"))
    return out


@pytest.fixture(scope="module")
def fine_results():
    """The sample's runs on sensors at 1/100 of the CAN resolution: {run: {variant: compare,
    "floor": {"float32": the float32-resolution floor}}}."""
    import dataclasses

    fine = _fine_overrides()
    scenarios = {n: load_scenario(n) for n in builtin_names()} | _campaign_scenarios()
    out = {}
    for name, sc in scenarios.items():
        sc = dataclasses.replace(sc, plant_overrides={**sc.plant_overrides, **fine})
        ref = run_rig(build_rig(sc)).signals
        out[name] = {"floor": {"float32": _floor(ref, sc, "float32")}}
        out[name] |= {v: compare(ref, run_rig(build_rig(sc, tcu_variant=v)).signals) for v in VARIANTS}
    return out


def test_the_rigs_sensor_quantization_is_what_turns_roundings_into_ticks(results, fine_results):
    """On the rig's CAN resolutions one sample a quantization step apart (0.02 rad/s of engine
    speed) is more than the bounds can take: at r_end = 2 rad/s^2 the lock-up moves a tick per
    0.002 rad/s of slip, and two closed loops that differ at all meet such a sample somewhere
    (docs/controller.md 10.3, the launch). Read 100 times finer, the same runs miss far less
    often, and so does float64 with its parameters perturbed at float32's resolution (the floor:
    any of its five perturbed runs): what is left of a format's misses is its arithmetic and
    the thresholds, not the rig's sensors."""
    def broken(res, who):
        return {n for n, r in res.items() if (r["floor"]["float32"] if who == "floor" else r[who])["broken"]}

    # the floor: 8 runs on the CAN resolutions, 4 on fine sensors (measured, five perturbations)
    coarse, fine = broken(results, "floor"), broken(fine_results, "floor")
    assert len(fine) <= len(coarse) // 2, (sorted(coarse), sorted(fine))
    # the variants, at most these on fine sensors: float32 4 -> 2, both of them runs the floor
    # misses as well; the fixed point 9 -> 10, so its misses are its own arithmetic (lock-ups
    # ticks apart, docs/number-formats.md), not the sensors' quantization
    for v in VARIANTS:
        assert broken(fine_results, v) <= KNOWN_FINE[v], (v, sorted(broken(fine_results, v)))
        assert all(fine_results[n][v]["phase_sequence_equal"] for n in fine_results), v
    assert len(broken(fine_results, "float32")) <= len(broken(results, "float32")) // 2
    assert broken(fine_results, "float32") <= broken(fine_results, "floor")


# the runs of envelope-fine-sensors (design seed, variant, base) in which the fixed-point TCU
# saturated, its formats then sized on the sample's ranges alone: dw.slip_lock_rad_s (a launch whose
# engine flared: 85 stores), dw.bias1 (on its clamp: 15, 5, 28), and with the design's seed 9
# the loops' telemetry (the slip loop's P part past 2048 N m in two launches: 76, 732)
FINE_SATURATED = ((8, 55, "launch"), (8, 528, "down-3-2"), (8, 557, "down-2-1"), (8, 557, "down-3-2"),
                  (9, 265, "launch"), (9, 496, "launch"))


@pytest.mark.parametrize("seed", sorted({s for s, _, _ in FINE_SATURATED}))
def test_the_fixed_point_tcu_holds_where_more_envelope_samples_saturated_it(seed):
    c = load_campaign(FINE_CAMPAIGN).with_overrides(seed=seed)
    cols = design_columns(c)
    runs = [(i, base) for s, i, base in FINE_SATURATED if s == seed]
    seeds = noise_seeds(c.seed, 0, max(i for i, _ in runs) + 1)
    for i, base in runs:
        b = next(k for k, sc in enumerate(c.bases) if sc.name == base)
        sc = variant_scenario(c, b, {k: v[i] for k, v in cols.items()}, int(seeds[i]), i)
        rig = build_rig(sc, tcu_variant="fixed")
        run_rig(rig)
        assert rig.tcu.overflows()["by_signal"] == {}, (seed, i, base)


# a long drive: up to 5th and down, twice
LONG_DRIVE_EVENTS = ((0.0, "pedal", 0.7), (1.0, "shift_to", 2), (3.0, "shift_to", 3), (5.5, "shift_to", 4),
                     (8.5, "shift_to", 5), (11.0, "pedal", 0.2), (12.0, "shift_to", 4), (15.0, "shift_to", 3),
                     (18.0, "shift_to", 2), (21.0, "pedal", 0.7), (22.0, "shift_to", 3), (25.0, "shift_to", 4),
                     (28.5, "shift_to", 5), (32.0, "pedal", 0.2), (33.0, "shift_to", 4), (36.0, "shift_to", 3),
                     (39.0, "shift_to", 2))
LONG_DRIVE = ('name = "long-drive"\nduration_s = 44.0\n[initial]\ngear = 1\nw_e = 250.0\n[clutch]\nwear = "b"\n'
              + "".join(f"[[events]]\nt = {t}\n{k} = {v}\n" for t, k, v in LONG_DRIVE_EVENTS))


@pytest.mark.parametrize("tau_bias_s", [0.005, 2.0, 5.0])
def test_the_bias_fits_means_hold_their_formats_for_any_memory(tmp_path, tau_bias_s):
    """The bias fit learns while the clutch is open, shift after shift, over a memory of
    tau_bias_s (the parameter table's [0.005, 5]). As sums with forgetting its count grew to
    tau_bias / dt, past the 512 its format (sized on the sample's 0.3 s) held: this drive
    saturated it 600 times in fixed point at 2 s. Measured means at 0.005 s track each sample,
    and a downshift's blip took them past the sample's range (238 stores). As weighted means
    bounded by what they average (controller.estimator, hil.formats.ranges): zero overflows at
    either end, and the same shifts as float64."""
    from controller.fixedrecords import overflow_counts
    from hil.runs.metrics import compute_metrics

    # the shifts keep the bearing within about 1.1 mm of the kiss point, inside the default
    # x_bias_open_mm (1.8): at 0.5 the fit learns in every shift, as this test needs
    (tmp_path / "d.toml").write_text(LONG_DRIVE + f"[tcu]\ntau_bias_s = {tau_bias_s}\nx_bias_open_mm = 0.5\n")
    sc = load_scenario(tmp_path / "d.toml")
    ref = build_rig(sc)
    sig = run_rig(ref).signals
    p, n = ref.tcu.tcu_p, float(ref.tcu.tcu_dw["bias_acc"][0])
    assert 0.1 < n <= 1.0  # 1 - f^k after k ticks of learning: about 0.7 s of them in this drive
    if tau_bias_s >= 2.0:
        assert n * p["tau_bias_s"] / p["dt_s"] > 512  # as a sum: past the old format
    rig = build_rig(sc, tcu_variant="fixed")
    fx = run_rig(rig).signals
    ts = rig.tcu
    assert overflow_counts({"dw": ts.tcu_dw, "u": ts.tcu_u, "y": ts.tcu_y})["total"] == 0
    kinds = [[(x["from_gear"], x["to_gear"], x["outcome"]) for x in compute_metrics(r)["shifts"]] for r in (sig, fx)]
    assert kinds[0] == kinds[1] and len(kinds[0]) >= 8 and all(k[2] == "completed" for k in kinds[0])
    assert compare(sig, fx)["phase_sequence_equal"]


ESTIMATES = ("T_c_hat_nm", "w_c_ref_rad_s", "T_s_ref_nm")
# of their range; the cone's torque carries the clutch-side observer's unexplained torque (the
# synchronization's drag compensation): 1.7e-5 measured (fault-random-loss)
ESTIMATE_REL = {"T_c_hat_nm": 1e-5, "w_c_ref_rad_s": 1e-5, "T_s_ref_nm": 2.5e-5}
# open loop, a decision a tick apart is a different command for a while (measured):
# robust-estimate's phases (up to 40 ticks apart), robust-downshift's learned kiss point (its
# detection a threshold, not a phase: x_kiss_est 1.3e-3 of its range apart, T_e_ref 0.066, T_c_hat 1.5e-3)
OPEN_LOOP_APART = {"robust-estimate", "robust-downshift"}


def test_open_loop_replay_float32_outputs_within_their_range_resolution():
    """Recorded float64 inputs of every built-in replayed into the float32 TCU: estimates agree
    to 1e-5 of their range everywhere (the cone's torque to 2.5e-5); the commands to 6e-3 of their range (measured: at most
    5.3e-3, the bearing in upshifts; mostly below 1e-3) wherever the phase
    decisions coincide tick for tick (a decision a tick apart is a different command for a
    while, and open loop nothing pulls it back: OPEN_LOOP_APART)."""
    from hil.formats.backtoback import REPLAY_OUTPUTS, replay_open_loop

    for name in builtin_names():
        r = replay_open_loop(load_scenario(name), "float32")
        if name in OPEN_LOOP_APART:
            assert r["phase_ticks"] <= 40 and max(r[f] for f in REPLAY_OUTPUTS) < 0.12, r
            assert max(r[f] for f in ESTIMATES) < 2e-3, r
            continue
        for f in ESTIMATES:
            assert r[f] < ESTIMATE_REL[f], (name, f, r[f])
        assert r["phase_ticks"] == 0, (name, r)
        for f in REPLAY_OUTPUTS:
            assert r[f] < 6e-3, (name, f, r[f])
