"""The paper's evaluation and ours, regenerated: ``python -m groundstation experiment``.

One module per experiment (``table3``, ``fig4``, ``fig5``, ``fig7``, ``noise``,
``channel``), each an :class:`~groundstation.experiments.common.Experiment` (plan,
compute, render); ``runs`` holds the measurements (pure functions of frozen tasks),
``executor`` where they run, ``report`` the command and the report around them.
"""
