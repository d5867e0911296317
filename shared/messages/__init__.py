"""Every message that travels on graspling's keys: frozen, typed dataclasses with a schema version.

Units are SI (metres, radians, seconds, newtons); positions are in the ``robot`` frame unless a field
says otherwise; orientations are unit quaternions ``(x, y, z, w)``. Each module holds one domain's
messages; the key table (:mod:`graspling.shared.keys`) says which key carries which.
"""

from graspling.shared.messages.common import Echo, Empty, ErrorReply, Pose
from graspling.shared.messages.experiment import (
    CoordinatorStatus,
    CorrectReply,
    CorrectRequest,
    CrossValidation,
    Tally,
)
from graspling.shared.messages.features import FeaturesRequest, ObjectFeatures
from graspling.shared.messages.icub import (
    ArmState,
    FingerContact,
    GraspReply,
    GraspRequest,
    LeaseReply,
    LeaseRequest,
    LiftReply,
    LiftRequest,
    MotionReply,
    MotionRequest,
    ReachReply,
    ReachRequest,
    SkinFrame,
    TorsoState,
)
from graspling.shared.messages.kinect import DepthFrame, PointCloudFrame, SnapshotRequest, Transform
from graspling.shared.messages.learner import (
    AxisError,
    AxisSelection,
    EvaluateReply,
    EvaluateRequest,
    PredictReply,
    PredictRequest,
    SweepPoint,
    TrainReply,
    TrainRequest,
    TrialAck,
    TrialRecord,
)
from graspling.shared.messages.world import (
    BodyGeometry,
    CatalogObject,
    ObjectCatalog,
    PlaceReply,
    PlaceRequest,
    SceneGeometry,
    Shape,
    WorldState,
    WorldTruth,
)

__all__ = [
    "ArmState",
    "AxisError",
    "AxisSelection",
    "BodyGeometry",
    "CatalogObject",
    "CoordinatorStatus",
    "CrossValidation",
    "Tally",
    "CorrectReply",
    "CorrectRequest",
    "DepthFrame",
    "Echo",
    "Empty",
    "ErrorReply",
    "EvaluateReply",
    "EvaluateRequest",
    "FeaturesRequest",
    "FingerContact",
    "GraspReply",
    "GraspRequest",
    "LeaseReply",
    "LeaseRequest",
    "LiftReply",
    "LiftRequest",
    "MotionReply",
    "MotionRequest",
    "ObjectCatalog",
    "ObjectFeatures",
    "PlaceReply",
    "PlaceRequest",
    "PointCloudFrame",
    "Pose",
    "PredictReply",
    "PredictRequest",
    "ReachReply",
    "ReachRequest",
    "SceneGeometry",
    "Shape",
    "SkinFrame",
    "TorsoState",
    "SnapshotRequest",
    "SweepPoint",
    "TrainReply",
    "TrainRequest",
    "Transform",
    "TrialAck",
    "TrialRecord",
    "WorldState",
    "WorldTruth",
]
