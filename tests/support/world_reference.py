"""The default world's reference arrays and their comparison within tolerances: the package's
own (workbench.data.synth.world_reference), which scripts/default_world_reference.py writes with."""

from workbench.data.synth.world_reference import (
    arrays_of_world,
    compare_worlds,
    load_reference,
    save_reference,
)

__all__ = ["arrays_of_world", "save_reference", "load_reference", "compare_worlds"]
