"""hil.nodes.spawned keeps asammdf (and pandas) out of the node processes only: python-can
would import it for its MF4 support, half of a node's start-up."""
import subprocess
import sys

import pytest

PROBE = "import sys, hil.nodes.spawned, can; print(sys.modules.get('asammdf', 'absent') is None, 'pandas' in sys.modules)"


@pytest.mark.parametrize("spawned, kept_out", [(True, True), (False, False)])
def test_asammdf_is_kept_out_of_spawned_node_processes_only(spawned, kept_out):
    pytest.importorskip("asammdf")
    # a spawned child's command line ends in --multiprocessing-fork (multiprocessing.spawn)
    argv = [sys.executable, "-c", PROBE] + (["--multiprocessing-fork"] if spawned else [])
    out = subprocess.run(argv, capture_output=True, text=True, timeout=120, check=True).stdout.split()
    assert out == [str(kept_out), str(not kept_out)]
