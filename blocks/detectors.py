"""The detectors of the rig's nodes and their bits in a node's per-tick detector word, defined once.

Each node logs one uint32 per tick (the TCU node's log field ``detectors``, the signals columns
``detectors_tcu`` and ``detectors_plant``) whose bit i is set while detector i is active on that
tick, so a report finds when each detector first fired. Bits are per node: the TCU's word and the
plant's word are two words, and a name says which node's word holds it (``DETECTORS``).

Two kinds of detector:

- E2E detectors of each received message, named ``MESSAGE.kind`` (bits ``E2E_KIND_BITS`` after the
  message's port base): ``crc`` (a frame failed its CRC this tick: corruption, a bit flip,
  masquerade under another DataID), ``counter`` (REPEATED or WRONGSEQUENCE this tick: freeze,
  repetition, jump), ``lost`` (OKSOMELOST this tick: frames missing between two good ones),
  ``length`` (a frame of the wrong DLC this tick), ``timeout`` (while no usable frame came for
  more than E2ETimeoutTime), ``invalid`` (while the message's E2E state machine is INVALID:
  its data is not used), ``rate`` (a frame came sooner than the DBC's cycle time allows,
  beyond a burst of hil.can.framecodec.RATE_BURST: a babbling sender of valid frames, which
  E2E cannot see). ``timeout`` and ``invalid`` are states, the others events on the tick the
  frame is checked.
- ``NODE.foreign`` (both nodes, bit ``DET_FOREIGN``: the spare bit 7 of the first message's
  block): a frame came whose id is none of the node's receive ports. The DBC describes the
  whole bus of the rig, so such a frame is a babbling or foreign sender (a flood at the highest
  priority costs the bus its bandwidth before it costs frames); an event on the tick it came.
- the TCU's plausibility detectors (controller.plausibility), named ``tcu.*``: set while the
  debounced check has confirmed a fault (what a valid frame cannot prove: ranges, rates,
  speeds against each other in gear).

Plain Python (no numpy, no numba), like blocks.codes: jitted code reads the module globals as
compile-time constants.
"""
from __future__ import annotations

# kinds of E2E detector per received message, bit offset within the message's block
E2E_KINDS = ("crc", "counter", "lost", "length", "timeout", "invalid", "rate")
E2E_CRC, E2E_COUNTER, E2E_LOST, E2E_LENGTH, E2E_TIMEOUT, E2E_INVALID, E2E_RATE = range(len(E2E_KINDS))
E2E_BLOCK = 8  # bits per received message (7 used; bit 7 of the first block is DET_FOREIGN)

# a frame of an id that is none of the node's receive ports came this tick (either node's word)
DET_FOREIGN = 1 << 7

# the messages each node receives, in its port order (hil.nodes.steps TCU_RX / PLANT_RX)
TCU_RX_MESSAGES = ("PLANT_Speeds", "PLANT_Actuation", "DRIVER")
PLANT_RX_MESSAGES = ("TCU_Command", "TCU_Status")

# the TCU's own detectors (controller.plausibility), above its three E2E blocks
DET_TCU_RANGE = 1 << 24      # a value non-finite or outside its physical range
DET_TCU_RATE_W_E = 1 << 25   # engine speed changes faster than an engine can
DET_TCU_RATE_W_C = 1 << 26   # clutch speed changes faster than the driveline can
DET_TCU_RATE_W_W = 1 << 27   # wheel speed changes faster than a car can
DET_TCU_RATE_X_C = 1 << 28   # bearing position moves faster than the actuator can
DET_TCU_RATIO = 1 << 29      # in gear, clutch speed is not ratio x wheel speed
DET_TCU_LOCK = 1 << 30       # engaged with the clutch closed, engine and clutch speeds differ
DET_TCU_GEAR = 1 << 31       # engaged, the gearbox reports another gear than the TCU's
# the spare bit 7 of the second message's block (as DET_FOREIGN is the first's): the word is full above
DET_TCU_FROZEN_W_C = 1 << 15  # the clutch speed reading frozen while the physics says the shaft moves
TCU_OWN = (
    ("tcu.range", DET_TCU_RANGE, "a speed, the bearing position, the torque estimate, the pedal or a gear code non-finite or outside its physical range"),
    ("tcu.rate_w_e", DET_TCU_RATE_W_E, "engine speed changed between two steps by more than the engine can"),
    ("tcu.rate_w_c", DET_TCU_RATE_W_C, "clutch speed changed between two steps by more than the driveline can"),
    ("tcu.rate_w_w", DET_TCU_RATE_W_W, "wheel speed changed between two steps by more than a car can"),
    ("tcu.rate_x_c", DET_TCU_RATE_X_C, "bearing position changed between two steps by more than the actuator can"),
    ("tcu.ratio", DET_TCU_RATIO, "in gear: clutch speed differs from gear ratio x final drive x wheel speed"),
    ("tcu.lock", DET_TCU_LOCK, "engaged with the clutch closed: engine speed differs from clutch speed"),
    ("tcu.gear", DET_TCU_GEAR, "engaged: the gearbox reports another gear than the TCU engaged"),
    ("tcu.frozen_w_c", DET_TCU_FROZEN_W_C, "the clutch speed reading did not change by one bit while the wheels (in gear) "
     "or the synchronizer's cone (synchronizing) moved the shaft"),
)


def e2e_bit(port: int, kind: int) -> int:
    """The bit of E2E detector `kind` (E2E_*) of the receiver's port `port`."""
    return 1 << (port * E2E_BLOCK + kind)


def _e2e_rows(node, messages):
    doc = {
        "crc": "a frame failed its CRC check (corruption, bit flip, masquerade)",
        "counter": "a frame was REPEATED or WRONGSEQUENCE (freeze, repetition, jump)",
        "lost": "frames missing between two good frames (OKSOMELOST)",
        "length": "a frame of the wrong length",
        "timeout": "no usable frame for more than E2ETimeoutTime",
        "invalid": "E2E state machine INVALID: the data is not used",
        "rate": "frames faster than the DBC cycle time allows (a babbling sender)",
    }
    return tuple((f"{m}.{k}", node, e2e_bit(p, i), doc[k])
                 for p, m in enumerate(messages) for i, k in enumerate(E2E_KINDS))


#: (name, node, bit, meaning) of every detector; node "tcu" or "plant" says whose word
_FOREIGN_DOC = "a frame whose id is none of the node's receive ports (a babbling or foreign sender)"
DETECTORS: tuple[tuple[str, str, int, str], ...] = (
    _e2e_rows("tcu", TCU_RX_MESSAGES) + _e2e_rows("plant", PLANT_RX_MESSAGES)
    + tuple((n, "tcu", b, d) for n, b, d in TCU_OWN)
    + (("tcu.foreign", "tcu", DET_FOREIGN, _FOREIGN_DOC), ("plant.foreign", "plant", DET_FOREIGN, _FOREIGN_DOC))
)
BY_NAME: dict[str, tuple[str, int]] = {n: (node, b) for n, node, b, _ in DETECTORS}


def fired(word: int, node: str) -> list[str]:
    """Names of the detectors of `node` whose bits are set in `word`."""
    return [n for n, nd, b, _ in DETECTORS if nd == node and word & b]
