"""JointCommandSelector: an arm's position command from one of two sources.

Inputs: diff_ik (differential IK's joint positions), joint_command, use_joint_command (bool).
Output: position = joint_command while use_joint_command, else diff_ik. Joint-space transits
bypass differential IK this way (see systems.lfd_source).
"""

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem


class JointCommandSelector(LeafSystem):
    def __init__(self, n: int):
        super().__init__()
        self._ik = self.DeclareVectorInputPort("diff_ik", n)
        self._joint = self.DeclareVectorInputPort("joint_command", n)
        self._use = self.DeclareAbstractInputPort("use_joint_command", AbstractValue.Make(False))
        self.DeclareVectorOutputPort("position", n, self._calc)

    def _calc(self, context, output) -> None:
        use = self._use.Eval(context)
        output.SetFromVector((self._joint if use else self._ik).Eval(context))
