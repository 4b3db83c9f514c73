"""Controller synthesis: H∞ mixed sensitivity, loop shaping, dynamic inversion, µ (D-K), and
discretization into coefficient files. Functions take and return :class:`control.StateSpace`."""
