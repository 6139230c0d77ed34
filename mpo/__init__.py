"""Mirror Preference Optimization: one library of preference objectives for NumPy, JAX and PyTorch.

    import mpo
    batch = mpo.PairBatch(logp_chosen, logp_rejected, ref_logp_chosen, ref_logp_rejected)
    loss = mpo.objective("dpo", beta=0.1)(batch)      # per-pair loss to minimise, shape (B,)

Only NumPy and array-api-compat are imported here; the caller's framework does the rest.
"""

from .batch import PairBatch
from .errors import ConfigError, FileFormatError, InputError, MPOError
from .learned import LearnedFunction
from .learned_objective import flat_params, learned_objective, learned_parts, named_params, with_flat_params
from .links import Link, list_links
from .mirror_maps import MirrorMap, list_mirror_maps
from .objective_file import load_objective, read_objective_file, save_objective
from .objectives import Objective, list_objectives, objective, objective_from_dict

__version__ = "0.1.0"

__all__ = [
    "PairBatch", "Objective", "objective", "objective_from_dict", "list_objectives", "save_objective",
    "load_objective", "read_objective_file", "learned_objective", "flat_params", "with_flat_params",
    "named_params", "learned_parts", "LearnedFunction", "MirrorMap", "Link", "list_mirror_maps", "list_links",
    "MPOError", "ConfigError", "InputError", "FileFormatError", "__version__",
]
