"""Generic tabular learners: integers in, integers out (docs/model.md §7).

They know nothing of robots or SimPy; the textbook maze tests drive them directly.
"""

from ..rng import RandomBlocks
from .base import TabularLearner, Update
from .dyna_q_plus import PLANNING_CHOICES, DynaQPlus, PlanningHook
from .exploration import Boltzmann, EpsilonGreedy, Exploration
from .model import TERMINAL, Model
from .q_lambda import QLambda
from .q_learning import QLearning
from .step_size import Constant, InverseCount, PowerCount, StepSize

__all__ = [
    "PLANNING_CHOICES",
    "TERMINAL",
    "Boltzmann",
    "Constant",
    "DynaQPlus",
    "EpsilonGreedy",
    "Exploration",
    "InverseCount",
    "Model",
    "PlanningHook",
    "PowerCount",
    "QLambda",
    "QLearning",
    "RandomBlocks",
    "StepSize",
    "TabularLearner",
    "Update",
]
