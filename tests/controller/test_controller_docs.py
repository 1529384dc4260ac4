"""docs/controller.md carries the generated parameter table, docs/number-formats.md the
generated fixed-point signal table."""
from pathlib import Path

from controller.params import TCU


def test_the_doc_parameter_table_is_the_generated_one():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "controller.md").read_text()
    assert TCU.markdown() in doc


def test_the_doc_fixed_point_signal_table_is_the_generated_one():
    from controller.fixedrecords import signal_table

    doc = (Path(__file__).resolve().parents[2] / "docs" / "number-formats.md").read_text()
    assert signal_table() in doc


def test_the_controller_reference_stays_a_reference():
    # issue 28: docs/controller.md is the controller's reference; investigations go to docs/notes/
    doc = (Path(__file__).resolve().parents[2] / "docs" / "controller.md").read_text()
    assert len(doc.splitlines()) <= 700
