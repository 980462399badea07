"""Drake's differential IK for an arm's grasp frame, with the parameters the planner's rollout
uses (motion.arm_model.diff_ik_parameters)."""

from pydrake.multibody.inverse_kinematics import DifferentialInverseKinematicsIntegrator

from rearrange_drake.motion.arm_model import DIFF_IK_PERIOD, ArmModel, diff_ik_parameters


def make_diff_ik(arm: ArmModel) -> DifferentialInverseKinematicsIntegrator:
    """A DifferentialInverseKinematicsIntegrator for the arm: its working joint limits, a
    share of its rated joint speeds, and no joint centering: TIAGo's top-down postures lie
    against the limits of its shoulder and wrist, and a pull towards a fixed posture drives
    joints into them until it sticks; with none it keeps to the branch the move was planned on
    (test_motion: test_tiagos_differential_ik_follows_a_move_near_its_joint_limits)."""
    return DifferentialInverseKinematicsIntegrator(
        arm.plant, arm.plant.world_frame(), arm.grasp_frame, DIFF_IK_PERIOD,
        diff_ik_parameters(arm))
