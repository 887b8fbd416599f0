"""Interactive teaching (the paper's Section V-B): the model proposes, an operator corrects, the
corrected sample is stored and the model retrains in the background.

- `teach(...)`: the loop (`p3 teach`); `evaluate_teaching(...)`: its test in the simulator.
- Operators: `SimulatedOperator` (corrects to the nearest valid pose) and
  `p3.teach.web.BrowserOperator` (a person, in a browser; needs the `teach` extra: FastAPI, uvicorn).
- `Robot`: what the loop needs from a robot; `SimRobot` implements it with p3's simulator.

Modules: `loop` (the loop), `session` (the teaching directory's files), `background` (the training
process and the newest weights), `report` (corrections and the test), `operators`, `robot`, `web`.
"""

from .background import BackgroundTrainer
from .loop import TeachConfig, teach
from .report import corrections_summary, evaluate_teaching, format_corrections
from .session import TeachError, read_log, read_session, session_inference, training_status
from .operators import Correction, Operator, Proposal, SimulatedOperator, correction_size
from .robot import Heightmap, Outcome, Robot, SetUp, SimRobot

__all__ = [
    "BackgroundTrainer",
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
