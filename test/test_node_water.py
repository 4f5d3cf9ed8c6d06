"""The tank node on its default scene (the water: DFSPH on the cubic spline) over real DDS:
its two solvers switched live. A module of its own: test_node's tank runs all through that
module, and two nodes named /tank on one domain would answer for each other."""
import numpy as np

from rosgraph import output, start, stop
from test_node import Probe, string_parameter, wait_for_diagnostic


def test_the_default_waters_solvers_switch_live_and_it_keeps_publishing(ros):
    """pressure_solver goes to pcisph and back during the collapse, each taken at once, and
    the clouds keep coming (``make build`` warms PCISPH's kernels: compiled at the first
    switch instead, for 21 s the node published nothing); wcsph, which the spline does not
    run, is refused with the reason."""
    proc = start("tank")
    probe = Probe()
    try:
        assert probe.until(lambda: probe.clouds, 180), "no cloud within 180 s:\n" + output(proc)
        for name in ("pcisph", "dfsph"):
            assert probe.set_many([string_parameter("pressure_solver", name)]).successful
            probe.clouds.clear()
            assert probe.until(lambda: len(probe.clouds) >= 20, 5), \
                f"{len(probe.clouds)} clouds in 5 s under {name}:\n" + output(proc)
            assert wait_for_diagnostic(probe, "pressure_solver", name)
        refused = probe.set_many([string_parameter("pressure_solver", "wcsph")])
        assert not refused.successful and "cubic_spline, which runs dfsph, pcisph" in refused.reason
        assert np.isfinite(probe.next_cloud()[0]).all()
    finally:
        probe.node.destroy_node()
        assert stop(proc) == 0, output(proc)
