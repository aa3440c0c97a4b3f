"""Typed failures of the measurement library; a job turns them into its readable reason and
its error code (``code``: stable, for MES systems to branch on)."""


class MeasurementError(Exception):
    """Base class: the measurement could not be made, for a reason a person can act on."""

    code = "measurement_error"


class InvalidInput(MeasurementError, ValueError):
    """The inputs or parameters do not fit (wrong image count, missing camera, bad value).

    A ValueError too, so validators at the API edge report it as a field error.
    """

    code = "invalid_input"


class PatternNotFound(MeasurementError):
    """The feature or target the pipeline looks for is not in the image."""

    code = "pattern_not_found"


class DegenerateFit(MeasurementError):
    """Too few or badly spread points to determine the fitted model."""

    code = "degenerate_fit"


class NotConverged(MeasurementError):
    """An iterative solver did not reach its tolerance."""

    code = "not_converged"
