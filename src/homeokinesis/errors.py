"""The package's exceptions: one base class, so callers can catch everything of ours."""


class HomeokinesisError(Exception):
    """Base class of every error raised by homeokinesis."""


class ConfigError(HomeokinesisError, ValueError):
    """A configuration key or value is invalid; the message names it and the valid choices."""


class SensorError(HomeokinesisError, ValueError):
    """A sensor vector was rejected (wrong shape, NaN or Inf); no state was changed."""


class ModelError(HomeokinesisError):
    """A simulator model could not be built or behaves badly (e.g. MuJoCo warnings)."""
