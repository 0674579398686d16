"""The four layers of the paper's Fig. 3 (Sec. 3.2), one file each.

Shape symbols: ``B`` controllers, ``n`` joints, ``d = 2n`` rule inputs,
``L`` labels per input, ``m = L**d`` rules, ``m_e`` error rules per joint.
"""
from .defuzzification import DefuzzificationLayer
from .implication import Implication, ImplicationLayer
from .input import InputLayer, LayerInput
from .rule_matching import RuleMatchingLayer

__all__ = [
    "DefuzzificationLayer",
    "Implication",
    "ImplicationLayer",
    "InputLayer",
    "LayerInput",
    "RuleMatchingLayer",
]
