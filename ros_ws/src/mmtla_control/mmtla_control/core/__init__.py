"""The ROS-free numerical core of MMTLA: importable with numpy and scipy only."""

from .bank import EstimatorBank, NonlinearEstimatorBank
from .linearizing import LinearizingController, NonlinearLinearizingController, virtual_input
from .loop import Scheme, SimResult, ThetaSchedule, simulate
from .lyapunov import is_hurwitz, lyapunov_P
from .projection import project_box, project_rate, project_simplex
from .switching import SwitchingSelector
from .weights import SecondLevelWeights

__all__ = [
    "EstimatorBank",
    "LinearizingController",
    "NonlinearEstimatorBank",
    "NonlinearLinearizingController",
    "Scheme",
    "SecondLevelWeights",
    "SimResult",
    "SwitchingSelector",
    "ThetaSchedule",
    "is_hurwitz",
    "lyapunov_P",
    "project_box",
    "project_rate",
    "project_simplex",
    "simulate",
    "virtual_input",
]
