"""The two-axis rate loop as one MIMO system: the rotor plant, servos and gyro path, exactly
discretized at the loop rate, closed with both axes' discrete controllers.

Plant path (continuous, :func:`continuous_path`)::

    u --transport delay--> servo (per axis) --deflection--> rotor --(p, q)--> anti-alias --> sampler
                                                                  \\--> attitude = integral of rate

Discretization (:func:`discrete_plant`) is exact: zero-order hold of the command over each loop
period ``T`` (matrix exponential), a transport delay ``m T + f`` as ``m`` (or ``m + 1``) stored
commands with the period split at ``f``, and a gyro latency ``m_y T + f_y`` as the sample of the
filtered rate taken at ``t_k - f_y`` (a state computed from the previous period) followed by
``m_y`` delay stages. The gyro's scale-factor and cross-axis errors are the static matrix ``S``.

The closed loop (:func:`close_pair`) uses the coefficient files' *discrete* matrices and the
firmware's signal conventions (``rate_error = rate_cmd - gyro``, attitude from the plant's state,
rate mode: ``attitude_cmd`` is the integral of the rate command). The analysis is linear:
saturation, slew limits, dead band and PWM quantization are left out (the SITL flies them).

Reported (:func:`analyze_pair`):

* MIMO closed-loop stability (spectral radius of the closed-loop matrix);
* disk margins at the plant input (balanced, skew 0), loop-at-a-time (one channel perturbed,
  the other closed) and simultaneous (both channels by independent complex gains in the disk:
  ``alpha = 1 / sup_w mu(S - I/2)`` with two complex scalar blocks, for which the D-scaled
  upper bound is exact), each with its frequency and the destabilizing complex gains; a
  brute-force check closes the loop with those gains and finds a pole on the unit circle;
* the largest coupling scaling ``s`` (``A_b, B_a = s x [plant.rotor.typical_coupling]``), the
  smallest servo bandwidth scaling and the largest gyro latency for which the loop stays
  stable: a scan for the first unstable point along the ray, then bisection on the closed-loop
  poles of the exactly discretized loop;
* µ of the coupled loop against the six real parameters ``(dm, dc, dk)`` of both axes plus the
  cross coupling ``A_b, B_a`` (range ``± typical``): AB13MD upper bound
  (:func:`fcsitl.analysis.mu.mu_upper`) on the loop in which the perturbation channels are
  sampled with the loop (zero-order hold of the LFT's ports: exact in the nominal loop, an
  ``O(w T)`` approximation in how a perturbation closes); lower bound by bisection on the
  *exact* perturbed loop along the sign vertices of the box and the power-iteration direction.

Modules (computation, then presentation: the python-control split of ``robust.py`` / ``freqplot.py``):

* :mod:`.path` - the plant path's configuration and its continuous model;
* :mod:`.discrete` - its exact discretization at the loop rate;
* :mod:`.loop` - the two controllers, the closed loop, the loop broken at the plant input, stability;
* :mod:`.margins` - disk margins (loop-at-a-time and simultaneous);
* :mod:`.limits` - the coupling, servo and latency limits;
* :mod:`.mu_loop` - µ of the coupled loop;
* :mod:`.pair` - the whole analysis of a pair (a JSON-ready dict), step responses, every method's pair;
* :mod:`.report` - the result as text (the report, the thesis comparison's markdown);
* :mod:`.figures` - the result as figures.

This package only re-exports them (``from fcsitl.analysis.coupled import analyze_pair`` keeps working).
"""

from __future__ import annotations

from .discrete import DPlant, discrete_plant
from .figures import write_figures
from .limits import (
    LATENCY_MAX_S,
    Setup,
    build_plant,
    coupling_limit,
    latency_limit,
    loop_radius,
    servo_limit,
    stability_limit,
)
from .loop import MARGINAL_TOL, AxisLaw, Loop, close_pair, load_pair, loop_at_input, marginal_poles, spectral_radius
from .margins import default_omega, dfreq, disk_gain_phase, disk_margins, perturbed_input_loop
from .mu_loop import exact_radius, mu_coupled, mu_setup, mu_upper_reg
from .pair import analyze_pair, method_comparison, step_responses
from .path import MODES, SERVOS, ContPath, PathConfig, continuous_path, path_config
from .report import comparison_markdown, format_report

__all__ = [
    "PathConfig",
    "path_config",
    "continuous_path",
    "discrete_plant",
    "load_pair",
    "close_pair",
    "loop_at_input",
    "spectral_radius",
    "disk_margins",
    "disk_gain_phase",
    "perturbed_input_loop",
    "stability_limit",
    "coupling_limit",
    "servo_limit",
    "latency_limit",
    "mu_coupled",
    "step_responses",
    "analyze_pair",
    "format_report",
    "write_figures",
    # also used by the tests and the thesis comparison
    "AxisLaw",
    "ContPath",
    "DPlant",
    "LATENCY_MAX_S",
    "Loop",
    "MARGINAL_TOL",
    "MODES",
    "SERVOS",
    "Setup",
    "build_plant",
    "comparison_markdown",
    "default_omega",
    "dfreq",
    "exact_radius",
    "loop_radius",
    "marginal_poles",
    "method_comparison",
    "mu_setup",
    "mu_upper_reg",
]
