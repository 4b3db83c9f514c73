"""Replay a batch flight through the real SITL: two processes, MAVLink, tlog (thin shell).

The flight's airframe and scenario are written as TOML files (:class:`~.flights.FlightBuilder`
gives the data, ``tomli_w`` writes it; floats round-trip exactly), ``fcsitl sitl`` flies them with
the flight's seed, and the replay's ``plant.csv`` is compared with the batch simulator's record of
the same flight (:func:`deviation`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import tomli_w

from ..plant.core import COLUMNS, read_csv

#: compared columns: body rates [rad/s] and actuator commands [normalized]
RATE_COLUMNS = ("rate_roll", "rate_pitch")
COMMAND_COLUMNS = ("u_roll", "u_pitch")


def write_flight(fb, values: dict[str, float], folder: Path) -> tuple[Path, Path]:
    """Write the flight's ``airframe.toml`` and ``scenario.toml`` into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    af = folder / "airframe.toml"
    scn = folder / "scenario.toml"
    af.write_text(tomli_w.dumps(fb.airframe_raw(values)))
    scn.write_text(tomli_w.dumps(fb.scenario_dict(values)))
    return af, scn


def deviation(batch_rows: np.ndarray, cols, data: np.ndarray) -> dict:
    """Largest differences between a batch record and a SITL ``plant.csv`` of the same flight.

    Returns ``{"rate_rad_s": max |d rate|, "command": max |d u|, "cycles": n}``; ``inf`` when the
    SITL flight has a different number of cycles.
    """
    if data.shape[0] != batch_rows.shape[0]:
        return {"rate_rad_s": float("inf"), "command": float("inf"), "cycles": int(data.shape[0])}
    out = {}
    for key, names in (("rate_rad_s", RATE_COLUMNS), ("command", COMMAND_COLUMNS)):
        d = 0.0
        for c in names:
            d = max(d, float(np.max(np.abs(batch_rows[:, COLUMNS.index(c)] - data[:, cols.index(c)]))))
        out[key] = d
    out["cycles"] = int(data.shape[0])
    return out


def replay(
    fb,
    values: dict[str, float],
    seed: int,
    coeff_files: dict,
    folder: Path,
    *,
    progress: bool = False,
    figures: str = "wait",
):
    """Fly one flight in the SITL; returns ``(exit code, summary, (cols, data) or None)``.

    ``figures``: the flight's ``response.png`` and ``actuators.png`` drawn before returning
    (``"wait"``, the campaign's replays) or not (``"none"``: only the trajectory is wanted)."""
    from ..sitl.run import SitlOptions, run_sitl

    folder = Path(folder)
    af, scn = write_flight(fb, values, folder / "flight")
    opts = SitlOptions(
        coeffs=[str(coeff_files[a]) for a in coeff_files],
        scenario=str(scn),
        seed=int(seed),
        airframe=str(af),
        out=str(folder),
        progress=progress,
        figures=figures,
    )
    code, summary = run_sitl(opts)
    csv = folder / "plant.csv"
    return code, summary, (read_csv(csv) if csv.exists() else None)


__all__ = ["deviation", "replay", "write_flight"]
