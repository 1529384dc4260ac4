"""The AUTOSAR E2E state machine (hil.can.e2esm) against tables of status sequences, its DBC
thresholds, and its place in the compiled receiver (hil.can.framecodec)."""
import numpy as np
import pytest

from hil.can.dbc import DEFAULT_DBC, DbcError, load_dbc
from hil.can.e2esm import (
    P_ERROR as E,
    P_NONEWDATA as N,
    P_OK as O,
    P_REPEATED as R,
    P_WRONGSEQUENCE as W,
    SM_INIT as I,
    SM_INVALID as X,
    SM_NODATA as D,
    SM_VALID as V,
    sm_check,
)
from hil.can.framecodec import frame_table, rx_check, rx_state, rx_tick, rx_valid, tx_frame, tx_state

MATRIX = load_dbc(DEFAULT_DBC)
TEXT = DEFAULT_DBC.read_text()


def _tab(window, min_ok_init, max_err_init, min_ok_valid, max_err_valid, min_ok_invalid, max_err_invalid):
    t = frame_table(MATRIX, "PLANT_Speeds").copy()
    (t["sm_window"], t["sm_min_ok_init"], t["sm_max_err_init"], t["sm_min_ok_valid"], t["sm_max_err_valid"],
     t["sm_min_ok_invalid"], t["sm_max_err_invalid"]) = (window, min_ok_init, max_err_init, min_ok_valid,
                                                          max_err_valid, min_ok_invalid, max_err_invalid)
    return t


# (thresholds, statuses fed, state after each): worked by hand from E2E_SMCheck (AUTOSAR R4.2)
TABLE = [
    # NODATA leaves on the first status that is neither ERROR nor NONEWDATA, without counting it
    ((3, 1, 0, 1, 1, 2, 0), [N, E, N, O, O], [D, D, D, I, V]),
    ((3, 1, 0, 1, 1, 2, 0), [R, O], [I, V]),  # REPEATED is "data": NODATA -> INIT
    # INIT: an error beyond MaxErrorStateInit -> INVALID; not enough OKs -> stay
    ((3, 1, 0, 1, 1, 2, 0), [O, E], [I, X]),
    ((4, 2, 1, 2, 2, 3, 0), [O, O, E, O], [I, I, I, V]),
    ((4, 2, 1, 2, 2, 3, 0), [O, W, R, N, O], [I, I, I, I, I]),  # OKs pushed out: never 2 in 4
    # VALID: one error tolerated (MaxErrorStateValid 1), the second in the window -> INVALID
    ((3, 1, 0, 1, 1, 2, 0), [O, O, O, E, O, E], [I, V, V, V, V, X]),
    ((3, 1, 0, 1, 1, 2, 0), [O, O, O, E, E], [I, V, V, V, X]),
    # VALID: REPEATED / WRONGSEQUENCE / NONEWDATA count as neither: INVALID once no OK is left
    ((3, 1, 0, 1, 1, 2, 0), [O, O, O, O, R, R, R], [I, V, V, V, V, V, X]),
    ((3, 1, 0, 1, 1, 2, 0), [O, O, O, O, N, W, N], [I, V, V, V, V, V, X]),
    # INVALID -> VALID needs MinOkStateInvalid OKs and no error left in the window
    ((3, 1, 0, 1, 1, 2, 0), [O, O, E, E, O, O, O], [I, V, V, X, X, X, V]),
    ((3, 1, 0, 1, 1, 2, 0), [O, O, O, R, R, R, O, R, O], [I, V, V, V, V, X, X, X, V]),
    # a window of 1: every status decides alone
    ((1, 1, 0, 1, 0, 1, 0), [O, O, E, O, R, O], [I, V, X, V, X, V]),
]


@pytest.mark.parametrize("config, statuses, states", TABLE)
def test_state_machine_follows_the_autosar_table(config, statuses, states):
    tab = _tab(*config)
    rx = rx_state()
    got = [int(sm_check(tab, rx, s)) for s in statuses]
    assert got == states
    # the counts are those of the window's contents
    w = rx["sm_window"][: config[0]]
    assert rx["sm_ok"] == np.count_nonzero(w == O) and rx["sm_err"] == np.count_nonzero(w == E)


def test_thresholds_come_from_the_dbc():
    cfg = MATRIX.messages["PLANT_Speeds"].e2e
    assert cfg.sm == (3, 1, 0, 1, 1, 2, 0)
    tab = frame_table(MATRIX, "DRIVER")
    assert (tab["sm_window"], tab["sm_min_ok_invalid"], tab["cycle_ms"]) == (3, 2, 10)


@pytest.mark.parametrize("old, new, error", [
    ('BA_DEF_DEF_  "E2EWindowSize" 3;', 'BA_DEF_DEF_  "E2EWindowSize" 0;', r"attribute E2EWindowSize = 0: allowed 1..16"),
    ('BA_DEF_DEF_  "E2EMinOkStateValid" 1;', 'BA_DEF_DEF_  "E2EMinOkStateValid" 4;',
     r"attribute E2EMinOkStateValid = 4: allowed 1..3 \(E2EWindowSize\)"),
    ('BA_DEF_DEF_  "E2EMinOkStateInvalid" 2;', 'BA_DEF_DEF_  "E2EMinOkStateInvalid" 1;\nBA_ "E2EMinOkStateInit" BO_ 160 2;',
     r"message PLANT_Speeds: attributes E2EMinOkStateValid 1 <= E2EMinOkStateInit 2 <= E2EMinOkStateInvalid 1 do not hold"),
    ('BA_DEF_DEF_  "E2EMaxErrorStateInvalid" 0;', 'BA_DEF_DEF_  "E2EMaxErrorStateInvalid" 2;',
     r"E2EMaxErrorStateValid 1 >= E2EMaxErrorStateInit 0 >= E2EMaxErrorStateInvalid 2 do not hold"),
])
def test_bad_thresholds_fail_in_one_line_naming_message_and_attribute(tmp_path, old, new, error):
    assert old in TEXT
    path = tmp_path / "bad.dbc"
    path.write_text(TEXT.replace(old, new))
    with pytest.raises(DbcError, match=error) as exc:
        load_dbc(path)
    assert "\n" not in str(exc.value) and str(path) in str(exc.value)


def test_missing_threshold_attribute_is_an_error(tmp_path):
    text = "\n".join(ln for ln in TEXT.splitlines() if "E2EMaxErrorStateValid" not in ln)
    path = tmp_path / "old.dbc"
    path.write_text(text)
    with pytest.raises(DbcError, match=r"missing attribute E2EMaxErrorStateValid"):
        load_dbc(path)


def test_receiver_uses_data_only_while_valid_and_counts_nonewdata_per_cycle():
    tab = frame_table(MATRIX, "PLANT_Speeds")
    tx, rx = tx_state(tab), rx_state()
    n = int(tab["length"])

    def send(tick, corrupt=False):
        tx_frame(tab, tx)
        data = tx["data"].copy()
        if corrupt:
            data[0] ^= 0x01
        rx_check(tab, rx, data, n, tick)
        rx_tick(tab, rx, tick)
        return bool(rx_valid(tab, rx, tick))

    assert send(0)  # first frame: INIT, usable (the start-up exception)
    assert send(1) and rx["sm_state"] == V
    assert send(2, corrupt=True)  # one CRC error: still VALID, the last good data is held
    assert not send(3, corrupt=True)  # the second in the window: INVALID
    assert not send(4) and not send(5)  # two good frames, but an error is still in the window
    assert send(6)
    # two ticks without a frame: two NONEWDATA, the third one makes it INVALID (no OK left)
    for t in (7, 8):
        rx_tick(tab, rx, t)
        assert rx_valid(tab, rx, t)
    rx_tick(tab, rx, 9)
    assert rx["sm_state"] == X and not rx_valid(tab, rx, 9)
    assert rx["n_invalid"] == 2
