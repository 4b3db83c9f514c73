"""``fcsitl tune``: controller tuning driven by the clearance campaign (docs/tune.md).

:mod:`.spec` (the ``[tune]`` table), :mod:`.space` (what is tunable per method, the pair a
point makes), :mod:`.objective` (the objective on a model set of flights), :mod:`.loop` (the
outer loop: optimise on the model set, run a campaign, add its failing flights, tune.json),
:mod:`.report` (the convergence figure).
"""
