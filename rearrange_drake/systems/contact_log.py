"""ArmContactLog: which objects each arm (its links or its gripper) touched, and when.

Inputs: contact_results, query_object and body_poses (the station's ports of those names).
Every period it reads the plant's contacts (point pairs and hydroelastic surfaces) and appends
a sample (t, arm, object, x, y) for each arm-object pair in contact, with where the object is.
It also keeps edges: where the object stood at the update before a pair's contact began and
at the first update after it ended, so the report can say how far a contact pushed it (the
object moves between samples). The report compares these with the moves (report.collisions).
And it samples the arms' contacts with themselves and each other, (t, arm, link, arm, link)
for each pair of arm bodies in contact but a gripper's own parts (its fingers meet when they
close on nothing): no plan means one (report.arm_self_contacts).
"""

import dataclasses as dc

from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import LeafSystem

from rearrange_drake.scene import SharedValue

PERIOD = 0.05  # s between samples


@dc.dataclass(frozen=True)
class ContactSamples(SharedValue):
    samples: tuple = ()  # ((t, arm name, object name, x, y), ...) in contact
    edges: tuple = ()  # ((t, arm, object, x, y), ...) the update before a contact, and after
    touching: frozenset = frozenset()  # (arm, object) pairs in contact at the last update
    last: tuple = ()  # (t, {object: (x, y)}) at the last update
    arm_pairs: tuple = ()  # ((t, arm, body, arm, body), ...) arm bodies touching each other,
    # by scoped name


def make_contact_log(station, period: float = PERIOD) -> "ArmContactLog":
    """An ArmContactLog for every arm (links and gripper) and object of a station."""
    plant = station.plant
    arms = {int(i): arm.name for arm in station.arms.values()
            for model in (arm.model, arm.gripper) for i in plant.GetBodyIndices(model)}
    objects = {int(station.object_body(name).index()): name for name in station.objects}
    grippers = {int(i): arm.name for arm in station.arms.values()
                for i in plant.GetBodyIndices(arm.gripper)}
    return ArmContactLog(plant, arms, objects, period, grippers)


class ArmContactLog(LeafSystem):
    def __init__(self, plant, arm_bodies: dict, object_bodies: dict, period: float = PERIOD,
                 gripper_bodies: dict | None = None):
        """arm_bodies: body index (int) -> arm name (arm links and gripper); object_bodies:
        body index (int) -> object name; gripper_bodies: the arm bodies that are a gripper's
        (body index -> arm name), whose contacts among themselves are not sampled."""
        super().__init__()
        self._plant, self._arm_bodies, self._object_bodies = plant, arm_bodies, object_bodies
        self._gripper_bodies = gripper_bodies or {}
        self._contacts = self.DeclareAbstractInputPort("contact_results",
                                                       AbstractValue.Make(ContactResults()))
        self._query = self.DeclareAbstractInputPort("query_object",
                                                    AbstractValue.Make(QueryObject()))
        self._poses = self.DeclareAbstractInputPort("body_poses",
                                                    AbstractValue.Make([RigidTransform()]))
        self._log = self.DeclareAbstractState(AbstractValue.Make(ContactSamples()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    def samples(self, context) -> tuple:
        return self._value(context).samples

    def edges(self, context) -> tuple:
        return self._value(context).edges

    def arm_pairs(self, context) -> tuple:
        return self._value(context).arm_pairs

    def _value(self, context) -> ContactSamples:
        return context.get_abstract_state(self._log).get_value()

    def _pairs(self, context):
        """(body index, body index) of every contact now."""
        results = self._contacts.Eval(context)
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            yield info.bodyA_index(), info.bodyB_index()
        if results.num_hydroelastic_contacts():
            inspector = self._query.Eval(context).inspector()
            body = lambda g: self._plant.GetBodyFromFrameId(inspector.GetFrameId(g)).index()
            for k in range(results.num_hydroelastic_contacts()):
                surface = results.hydroelastic_contact_info(k).contact_surface()
                yield body(surface.id_M()), body(surface.id_N())

    def _update(self, context, state) -> None:
        found, arm_pairs = set(), set()
        for a, b in self._pairs(context):
            a, b = int(a), int(b)
            for x, y in ((a, b), (b, a)):
                if x in self._arm_bodies and y in self._object_bodies:
                    found.add((self._arm_bodies[x], self._object_bodies[y]))
            if a in self._arm_bodies and b in self._arm_bodies and not self._one_gripper(a, b):
                arm_pairs.add(tuple(sorted(((self._arm_bodies[a], self._name(a)),
                                            (self._arm_bodies[b], self._name(b))))))
        log = self._value(context)
        t = round(context.get_time(), 3)
        poses = self._poses.Eval(context)
        where = {obj: (round(float(poses[i].translation()[0]), 4),
                       round(float(poses[i].translation()[1]), 4))
                 for i, obj in self._object_bodies.items()}
        samples = log.samples + tuple((t, arm, obj, *where[obj]) for arm, obj in sorted(found))
        edges = log.edges
        if log.last:
            t_last, where_last = log.last
            edges += tuple((t_last, arm, obj, *where_last[obj])
                           for arm, obj in sorted(found - log.touching))
        edges += tuple((t, arm, obj, *where[obj]) for arm, obj in sorted(log.touching - found))
        arm_samples = log.arm_pairs + tuple((t, *p, *q) for p, q in sorted(arm_pairs))
        state.get_mutable_abstract_state(self._log).set_value(
            ContactSamples(samples, edges, frozenset(found), (t, where), arm_samples))

    def _name(self, body_index: int) -> str:
        """The body's scoped name ("tiago_gripper::body"): a gripper's body is just "body"."""
        return self._plant.get_body(BodyIndex(body_index)).scoped_name().get_full()

    def _one_gripper(self, a: int, b: int) -> bool:
        grippers = self._gripper_bodies
        return a in grippers and b in grippers and grippers[a] == grippers[b]
