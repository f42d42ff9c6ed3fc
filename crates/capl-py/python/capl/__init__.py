"""capl: constraint-aware learning of policies by demonstration (Armesto et al., "Constraint-
aware learning of policies by demonstration", IJRR 2018), from numpy.

Samples are rows: states ``x`` of shape ``(T, d)`` and actions ``u`` of shape ``(T, n)``, C or
Fortran order, float64 (other dtypes and lists are converted). Every numeric call releases
the GIL. Errors are :class:`capl.Error` subclasses carrying capl's message; bad input raises
:class:`capl.InputError`, which is also a ``ValueError``.

>>> import numpy as np, capl
>>> x = np.random.default_rng(0).normal(size=(200, 2))
>>> u = np.outer(np.random.default_rng(1).normal(size=200), [1.0, -1.0])  # along (1, -1)
>>> c = capl.learn_constraint(x, u, s=1)
>>> bool(np.allclose(c.N(x[0]) @ c.N(x[0]), c.N(x[0])))
True
"""

from ._capl import (
    Chain,
    ConstraintModel,
    Controller,
    Dataset,
    Demonstration,
    Model,
    Policy,
    Surface,
    World,
    __version__,
    fit_policy,
    import_ros2,
    learn,
    learn_constraint,
    learn_recordings,
    recording_stats,
    learn_from_stats,
    merge_stats,
    load_model,
    ncpe,
    nppe,
    nupe,
    read_dataset,
    serve_live,
    simulate,
    write_dataset,
)
from ._errors import DataError, Error, FitError, InputError, RoundNeeded

__all__ = [
    "Chain",
    "ConstraintModel",
    "Controller",
    "DataError",
    "Dataset",
    "Demonstration",
    "Error",
    "FitError",
    "InputError",
    "Model",
    "Policy",
    "RoundNeeded",
    "Surface",
    "World",
    "__version__",
    "fit_policy",
    "import_ros2",
    "learn",
    "learn_constraint",
    "learn_recordings",
    "recording_stats",
    "learn_from_stats",
    "merge_stats",
    "load_model",
    "ncpe",
    "nppe",
    "nupe",
    "read_dataset",
    "serve_live",
    "simulate",
    "write_dataset",
]
