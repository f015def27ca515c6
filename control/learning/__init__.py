"""Learnt visual-servo controllers of Pan et al. 2018: FCMAC-T-S and its classical CMAC baseline (pure numpy).

Both map an image feature error vector (N inputs, e.g. 8 = 4 points x (u, v) pixel errors) to
the joint angle variation of one control step (M outputs), trained on (feature error -> joint
variation) pairs recorded from IBVS runs. quantisation.py is the shared input side (eqs. 13-15,
Figs. 5-6, the hypercube hash), fcmac_ts.py the fuzzy T-S model (eqs. 16-24), cmac.py Albus's
CMAC, table_model.py what the two share (checks, the model shell, the epoch loop), model_file.py the
file format.
"""

from control.learning.cmac import Cmac
from control.learning.fcmac_ts import ActiveRules, FcmacTs
from control.learning.model_file import ModelFileError, load_model, save_model
from control.learning.quantisation import (
    MEMBERSHIP_FLOOR,
    HypercubeHash,
    InputLayout,
    InputTables,
    active_blocks,
    active_memberships,
    block_span,
    clip_inputs,
    element_indices,
    state_variables,
    triangular_membership,
)
from control.learning.table_model import HashedTableModel, train_epochs

__all__ = [
    "MEMBERSHIP_FLOOR",
    "ActiveRules",
    "Cmac",
    "FcmacTs",
    "HashedTableModel",
    "HypercubeHash",
    "InputLayout",
    "InputTables",
    "ModelFileError",
    "active_blocks",
    "active_memberships",
    "block_span",
    "clip_inputs",
    "element_indices",
    "load_model",
    "save_model",
    "state_variables",
    "train_epochs",
    "triangular_membership",
]
