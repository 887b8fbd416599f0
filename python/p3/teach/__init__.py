"""Interactive teaching (the paper's Section V-B): the model proposes, an operator corrects, the
corrected sample is stored and the model retrains in the background.

- `teach(...)`: the loop (`p3 teach`); `evaluate_teaching(...)`: its test in the simulator.
- Operators: `SimulatedOperator` (corrects to the nearest valid pose) and
  `p3.teach.web.BrowserOperator` (a person, in a browser; needs the `teach` extra: FastAPI, uvicorn).
- `Robot`: what the loop needs from a robot; `SimRobot` implements it with p3's simulator.
"""

from .loop import TeachConfig, TeachError, corrections_summary, evaluate_teaching, format_corrections, read_log, read_session, session_inference, teach, training_status
from .operators import Correction, Operator, Proposal, SimulatedOperator, correction_size
from .robot import Heightmap, Outcome, Robot, SetUp, SimRobot

__all__ = [
    "Correction",
    "Heightmap",
    "Operator",
    "Outcome",
    "Proposal",
    "Robot",
    "SetUp",
    "SimRobot",
    "SimulatedOperator",
    "TeachConfig",
    "TeachError",
    "correction_size",
    "corrections_summary",
    "evaluate_teaching",
    "format_corrections",
    "read_log",
    "read_session",
    "session_inference",
    "teach",
    "training_status",
]
