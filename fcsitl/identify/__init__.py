"""System identification: from a flight log with a frequency sweep to an airframe file.

Rooms: :mod:`.readers` (our tlog / plant.csv, ArduPilot DataFlash, PX4 ULog; the sweep
segments), :mod:`.freqresp` (composite-window frequency response, closed-loop estimate,
coherence), :mod:`.fit` (the rate model by the CIFER cost, Cramer-Rao bounds, insensitivities,
correlation), :mod:`.airframe_out` (the airframe TOML and the JSON report), :mod:`.figures`
(Bode with coherence, the time-domain check). docs/identify.md.
"""
