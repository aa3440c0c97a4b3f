"""ORM models: the domain of an inspection cell, for all five pipelines.

rig -> cameras (roles); calibration sessions per rig (one active); recipes (immutable versions
with features); jobs (one recipe version, inputs by blob hash, lifecycle state) -> feature
results and artifacts. Blobs are content-addressed files; the table holds their metadata.
Sphere artefacts are the CMM-measured references a sphere target is tracked by.
"""

from datetime import UTC, datetime
from typing import Any, ClassVar, Literal

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
    text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

from measurement.calibration.drift_limits import DriftVerdict
from measurement.tolerance import JobDecision

# What the status and verdict columns hold: strings in the database, checked by mypy here and
# stated as enumerations in the API's schema.
JobKind = Literal["measurement", "calibration"]
JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
ACTIVE: tuple[JobStatus, ...] = ("queued", "running")
FINAL: tuple[JobStatus, ...] = ("succeeded", "failed", "cancelled")
CalibrationStatus = Literal["draft", "queued", "running", "succeeded", "failed"]
JobVerdict = Literal["pass", "fail"]
CalibrationVerdict = Literal["good", "usable", "poor"]

NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class UTCDateTime(TypeDecorator[datetime]):
    """Timezone-aware UTC datetimes on every backend (SQLite stores them naive)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        return None if value is None else value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def utcnow() -> datetime:
    return datetime.now(UTC)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        datetime: UTCDateTime(),
        dict[str, Any]: JSON,
        list[Any]: JSON,
    }


class Rig(Base):
    __tablename__ = "rigs"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    retired_at: Mapped[datetime | None]  # hidden, refused for new work, kept for history
    cameras: Mapped[list["Camera"]] = relationship(
        back_populates="rig", order_by="Camera.id", cascade="all, delete-orphan"
    )


class Camera(Base):
    """A camera of a rig, named by role: c1 for a single camera, left/right, or c1..cN."""

    __tablename__ = "cameras"
    __table_args__ = (UniqueConstraint("rig_id", "role"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    rig_id: Mapped[int] = mapped_column(ForeignKey("rigs.id", ondelete="CASCADE"), index=True)
    role: Mapped[str] = mapped_column(String(32))
    model: Mapped[str] = mapped_column(String(100), default="")
    serial: Mapped[str] = mapped_column(String(100), default="")
    width: Mapped[int]
    height: Mapped[int]
    pixel_pitch_um: Mapped[float | None]
    rig: Mapped[Rig] = relationship(back_populates="cameras")


class Blob(Base):
    """Metadata of a content-addressed file under data_dir/objects/ab/cd/<sha256>."""

    __tablename__ = "blobs"
    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    size: Mapped[int] = mapped_column(BigInteger)
    media_type: Mapped[str] = mapped_column(String(100))
    width: Mapped[int | None]
    height: Mapped[int | None]
    channels: Mapped[int | None]
    bit_depth: Mapped[int | None]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class CalibrationSession(Base):
    """A calibration of a rig: target, camera model, views and, once done, result and quality.

    result holds cameras by role (camera matrix, distortion, size, model), their poses in the
    rig frame and reference planes; at most one session per rig is active.
    """

    __tablename__ = "calibration_sessions"
    __table_args__ = (
        Index(
            "uq_calibration_sessions_active_rig",
            "rig_id",
            unique=True,
            sqlite_where=text("is_active = 1"),
            postgresql_where=text("is_active"),
        ),
    )
    id: Mapped[int] = mapped_column(primary_key=True)
    rig_id: Mapped[int] = mapped_column(ForeignKey("rigs.id", ondelete="RESTRICT"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    mode: Mapped[str] = mapped_column(String(32))  # mono | stereo | multi | reference_plane
    camera_model: Mapped[str] = mapped_column(String(32))  # pinhole | rational | fisheye
    target: Mapped[dict[str, Any]] = mapped_column(default=dict)
    # more targets; a view names its target by index, 0 being ``target``
    extra_targets: Mapped[list[Any]] = mapped_column(default=list, server_default=text("'[]'"))
    # what the calibration holds instead of estimating, and models by camera (FitOptionsIn)
    options: Mapped[dict[str, Any]] = mapped_column(default=dict, server_default=text("'{}'"))
    source: Mapped[str] = mapped_column(String(16))  # computed | imported
    status: Mapped[CalibrationStatus] = mapped_column(String(16))
    result: Mapped[dict[str, Any] | None]
    quality: Mapped[dict[str, Any] | None]
    verdict: Mapped[CalibrationVerdict | None] = mapped_column(String(16))
    is_active: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    retired_at: Mapped[datetime | None]
    # when it was last made active, with the reason given for a poor one (or the warning a
    # usable one was activated with)
    activated_at: Mapped[datetime | None]
    activation_note: Mapped[str | None] = mapped_column(Text)
    views: Mapped[list["CalibrationView"]] = relationship(
        order_by="CalibrationView.index", cascade="all, delete-orphan"
    )


class CalibrationView(Base):
    """One uploaded target image of a calibration session, for one camera role."""

    __tablename__ = "calibration_views"
    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(
        ForeignKey("calibration_sessions.id", ondelete="CASCADE"), index=True
    )
    index: Mapped[int]
    camera_role: Mapped[str] = mapped_column(String(32))
    filename: Mapped[str] = mapped_column(String(255))
    blob_sha256: Mapped[str] = mapped_column(ForeignKey("blobs.sha256", ondelete="RESTRICT"))
    target_index: Mapped[int] = mapped_column(Integer, default=0, server_default=text("0"))
    # guided capture's detection of the session's target, once made: the points (N, 2) px,
    # or why it was not found
    points: Mapped[list[Any] | None]
    not_found: Mapped[str | None] = mapped_column(Text)


class CalibrationCheck(Base):
    """A drift check of a calibration: a few board views taken later, against it
    (measurement.calibration.drift). result: by camera and camera pair, what was measured;
    images: the views checked, by role, file name and blob."""

    __tablename__ = "calibration_checks"
    id: Mapped[int] = mapped_column(primary_key=True)
    calibration_id: Mapped[int] = mapped_column(
        ForeignKey("calibration_sessions.id", ondelete="CASCADE"), index=True
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    verdict: Mapped[DriftVerdict] = mapped_column(String(16))
    drift_px: Mapped[float] = mapped_column(Float)
    alarm_px: Mapped[float] = mapped_column(Float)
    rule: Mapped[str] = mapped_column(Text)
    result: Mapped[dict[str, Any]]
    images: Mapped[list[Any]]


class Recipe(Base):
    """One immutable version of a recipe: pipeline, validated parameters, features."""

    __tablename__ = "recipes"
    __table_args__ = (UniqueConstraint("name", "version"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), index=True)
    version: Mapped[int]
    description: Mapped[str] = mapped_column(Text, default="")
    pipeline: Mapped[str] = mapped_column(String(100))
    pipeline_version: Mapped[str] = mapped_column(String(32))
    params: Mapped[dict[str, Any]] = mapped_column(default=dict)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    retired_at: Mapped[datetime | None]
    features: Mapped[list["RecipeFeature"]] = relationship(
        order_by="RecipeFeature.id", cascade="all, delete-orphan"
    )


class RecipeFeature(Base):
    """A feature of a recipe with its nominal and deviation limits (lower <= 0 <= upper usually);
    a limit left null: none on that side (an upper limit only, for a form or position error)."""

    __tablename__ = "recipe_features"
    __table_args__ = (UniqueConstraint("recipe_id", "name"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    recipe_id: Mapped[int] = mapped_column(ForeignKey("recipes.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(100))
    unit: Mapped[str] = mapped_column(String(16))
    nominal: Mapped[float]
    lower_tol: Mapped[float | None]
    upper_tol: Mapped[float | None]


class Job(Base):
    """A unit of work. The row is the source of truth for its state; workers get its id only.

    claim_token names the attempt that may write results: a stale runner cannot finish a job
    that another attempt has taken over.
    """

    __tablename__ = "jobs"
    __table_args__ = (
        Index("ix_jobs_status_id", "status", "id"),
        Index("ix_jobs_created_at", "created_at"),
    )
    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[JobKind] = mapped_column(String(16), default="measurement")
    # measurement jobs run a recipe; calibration jobs compute the session in calibration_id
    recipe_id: Mapped[int | None] = mapped_column(
        ForeignKey("recipes.id", ondelete="RESTRICT"), index=True
    )
    rig_id: Mapped[int] = mapped_column(ForeignKey("rigs.id", ondelete="RESTRICT"))
    calibration_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration_sessions.id", ondelete="RESTRICT")
    )
    status: Mapped[JobStatus] = mapped_column(String(16), default="queued")
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    stage: Mapped[str] = mapped_column(String(64), default="")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    claim_token: Mapped[str | None] = mapped_column(String(64))
    worker: Mapped[str | None] = mapped_column(String(200))
    heartbeat_at: Mapped[datetime | None]
    error: Mapped[str | None] = mapped_column(Text)
    error_code: Mapped[str | None] = mapped_column(String(64))
    verdict: Mapped[JobVerdict | None] = mapped_column(String(16))
    decision: Mapped[JobDecision | None] = mapped_column(String(20))
    pipeline_version: Mapped[str | None] = mapped_column(String(32))
    stage_ms: Mapped[dict[str, Any] | None]
    requester: Mapped[str] = mapped_column(String(200), default="")
    part_serial: Mapped[str | None] = mapped_column(String(200), index=True)
    lot: Mapped[str | None] = mapped_column(String(200))
    station: Mapped[str | None] = mapped_column(String(200))
    idempotency_key: Mapped[str | None] = mapped_column(String(200), unique=True)
    request_hash: Mapped[str | None] = mapped_column(String(64))
    webhook_url: Mapped[str | None] = mapped_column(String(2000))
    # webhook outbox: 'pending' is set with the final status; deliveries retry with backoff
    webhook_status: Mapped[str | None] = mapped_column(String(200))
    webhook_attempts: Mapped[int] = mapped_column(Integer, default=0)
    webhook_next_at: Mapped[datetime | None]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    inputs: Mapped[list["JobInput"]] = relationship(
        order_by="JobInput.index", cascade="all, delete-orphan"
    )
    results: Mapped[list["FeatureResult"]] = relationship(
        order_by="FeatureResult.id", cascade="all, delete-orphan"
    )
    artifacts: Mapped[list["Artifact"]] = relationship(
        order_by="Artifact.id", cascade="all, delete-orphan"
    )
    vectors: Mapped[list["VectorResult"]] = relationship(
        order_by="VectorResult.id", cascade="all, delete-orphan"
    )
    recipe: Mapped[Recipe | None] = relationship()


class JobInput(Base):
    """One input of a job: an image (blob, camera role, original file name, group index (its
    station, for a moving part; its frame, for a sequence) and when it was taken), or a file
    the pipeline takes besides (kind: one of its Needs.files; no camera role, group or time)."""

    __tablename__ = "job_inputs"
    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    index: Mapped[int]
    kind: Mapped[str] = mapped_column(String(32), default="image", server_default="image")
    camera_role: Mapped[str] = mapped_column(String(32))
    filename: Mapped[str] = mapped_column(String(255))
    group: Mapped[int | None] = mapped_column("group_index")
    timestamp_s: Mapped[float | None]
    blob_sha256: Mapped[str] = mapped_column(ForeignKey("blobs.sha256", ondelete="RESTRICT"))


class FeatureResult(Base):
    """A measured feature. Without a recipe tolerance, nominal and verdict fields are null;
    a feature the pipeline could not measure has no value, passed False, decision
    'not_measured' and the reason in not_measured."""

    __tablename__ = "feature_results"
    __table_args__ = (Index("ix_feature_results_name_job", "name", "job_id"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(100))
    unit: Mapped[str] = mapped_column(String(16))
    measured: Mapped[float | None]
    uncertainty: Mapped[float | None]
    nominal: Mapped[float | None]
    deviation: Mapped[float | None]
    lower_tol: Mapped[float | None]
    upper_tol: Mapped[float | None]
    passed: Mapped[bool | None]
    decision: Mapped[str | None] = mapped_column(String(20))
    uncertainty_ratio: Mapped[float | None]
    not_measured: Mapped[str | None] = mapped_column(Text)
    details: Mapped[dict[str, Any]] = mapped_column(default=dict)


class VectorResult(Base):
    """A quantity measured with several components (a 3D position, a pose): values, units
    and their covariance as lists, in the frame named by frame (millimetres, radians)."""

    __tablename__ = "vector_results"
    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(100))
    frame: Mapped[str] = mapped_column(String(32))
    components: Mapped[list[Any]]
    units: Mapped[list[Any]]
    values: Mapped[list[Any]]
    covariance: Mapped[list[Any] | None]


class Artifact(Base):
    """A file a job produced (overlay image, point cloud, 3D scene), stored as a blob."""

    __tablename__ = "artifacts"
    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(32))
    name: Mapped[str] = mapped_column(String(255))
    media_type: Mapped[str] = mapped_column(String(100))
    blob_sha256: Mapped[str] = mapped_column(ForeignKey("blobs.sha256", ondelete="RESTRICT"))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class SphereArtefactRecord(Base):
    """A calibrated sphere artefact (measurement.spheres.artefact): its spheres as measured
    on a CMM, [{"id", "x", "y", "z", "diameter"}] in mm in the artefact's frame."""

    __tablename__ = "artefacts"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    spheres: Mapped[list[Any]]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
