"""The engine's torque lag: learned from the ECU's estimate, and inverted in the shift phases.

An engine follows a torque request with a lag (the air path rises in tens of ms, up to
0.1 s and more on a turbo engine; the ignition path cuts in a few ms). The shift phases plan
the engine's torque tick by tick (the fade, the synchronization's speed, the landing of the
slip, controller.closing), and a lagging engine turns a planned landing into a late one: the
slip locks at the rate of the torque it still lacks. Ours:

- a first-order model of the engine, T_model, driven by the requests sent, with one learned
  time constant per direction (tau_e_hat_s[0] cutting, [1] rising, never below the cut's:
  the air path is not faster than the ignition's, and a shift's fade teaches the cut before
  its landing needs the rise);
- learning while the request moves faster than T_lag_rate_nm_s: the engine's torque
  as the TCU believes it (ECU estimate less the learned bias) further from the request than the
  model says -> a longer lag (a gradient step of k_tau_e per N m of model error and second),
  within [0, tau_e_max_s];
- in the shift phases the request sent leads: T_sent = T_want + (tau_hat / t_e_lead_s)
  (T_want - T_model), so that the modelled engine, and the real one if the model is right,
  follows T_want with t_e_lead_s instead of tau_hat. With tau_hat = 0 the request is sent as
  the law wants it, bit for bit.
"""
from blocks.codes import ENGAGED, NEUTRAL, SAFE
from blocks.jit import njit
from controller.precision import lit
from controller.saturation import clamp


@njit
def engine_lag_reset(p, dw):
    dw["tau_e_hat_s"][0] = 0.0
    dw["tau_e_hat_s"][1] = 0.0
    dw["T_e_model_nm"] = dw["T_e_ref_nm"]
    dw["T_e_sent_nm"] = dw["T_e_ref_nm"]


@njit
def engine_lag_step(p, dw, T_hat, lead):
    """Learn from this tick's estimate T_hat (N m: the torque the engine gave for the requests
    sent so far), then send this tick's request `dw["T_e_ref_nm"]` (dw["T_e_sent_nm"]), led if
    `lead`."""
    sent = dw["T_e_sent_nm"]
    T_m = dw["T_e_model_nm"]
    d = sent - T_m
    zero = lit(d, 0.0)
    tau_now = dw["tau_e_hat_s"][1 if d > zero else 0]
    T_m = T_m + d * p["dt_s"] / (tau_now + p["dt_s"])
    dw["T_e_model_nm"] = T_m
    want = dw["T_e_ref_nm"]
    if lead:
        gain = dw["tau_e_hat_s"][1 if want > T_m else 0] * p["inv_t_e_lead"]
        want = clamp(want + gain * (want - T_m), p["T_e_min_nm"], p["T_e_max_nm"])
    # a phase's law that starts from another torque than the last one sent reaches it over
    # the phase's first ticks, at T_e_step_max a tick: a phase change never steps the request
    if dw["k_phase"] <= p["n_bumpless"]:
        want = clamp(want, sent - p["T_e_step_max_nm"], sent + p["T_e_step_max_nm"])
    dw["T_e_sent_nm"] = want
    step = want - sent
    if abs(step) > p["T_lag_step_nm"]:
        # a request on the move: the engine further behind it than the model says -> a longer lag
        k = 1 if step > zero else 0
        behind = T_m - T_hat if k == 1 else T_hat - T_m
        tau = dw["tau_e_hat_s"][k]
        dw["tau_e_hat_s"][k] = clamp(tau + p["k_tau_e_dt"] * behind, zero, p["tau_e_max_s"])
        if dw["tau_e_hat_s"][1] < dw["tau_e_hat_s"][0]:
            dw["tau_e_hat_s"][1] = dw["tau_e_hat_s"][0]  # the air path is never faster than the ignition's


@njit
def leads(phase):
    """The phases whose engine torque plan is led: the shift phases (driving, neutral and SAFE
    leave the engine its own response)."""
    return phase != SAFE and phase != ENGAGED and phase != NEUTRAL
