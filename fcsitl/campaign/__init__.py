"""Clearance campaigns: thousands of flights over the uncertainty, worst cases found and replayed.

* :mod:`.params` - the uncertain parameters and how a value reaches the scenario or the airframe;
* :mod:`.flights` - one flight's scenario and airframe, and N flights as batch-simulator inputs;
* :mod:`.sim` - the batch flight: firmware chain + plant, every MAVLink crossing mirrored;
* :mod:`.scalar` - the same flight through the scalar code (the firmware class, no sockets);
* :mod:`.spec` - the campaign file;
* :mod:`.tasks` - a chunk of flights as a task and its per-flight table;
* :mod:`.files` - the campaign folder's JSON and Parquet files;
* :mod:`.engine` - plan, chunks, resume, Dask;
* :mod:`.search` - worst-case search and the stability bisection;
* :mod:`.replay`, :mod:`.report` - SITL replays, summary.json and figures.

See docs/campaign.md.
"""
