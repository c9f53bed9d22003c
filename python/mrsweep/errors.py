"""Exceptions and warnings a user of mrsweep sees.

The Rust core raises these same classes (``rust/python.rs``): one class per
error kind, every one a :class:`ConfigError` and so a ``ValueError``.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A config value breaks a rule.

    ``key`` is the dotted path of the offending key (``"plant.m1"``,
    ``"case.pid.controller.kp"``, ``"disturbance.harmonics.0.freq_hz"``), or ``""``
    for a problem with the whole file (unreadable, TOML syntax). ``rule`` says
    what is wrong. ``case`` names the case the error showed in (None: not
    case-specific). ``str(err)`` is ``"key: rule"``.
    """

    def __init__(self, key: str, rule: str, case: str | None = None) -> None:
        super().__init__(f"{key}: {rule}")
        self.key = key
        self.rule = rule
        self.case = case

    def __reduce__(self) -> tuple[type[ConfigError], tuple[str, str, str | None]]:
        # Exceptions pickle their ``args`` by default (here the joined message),
        # which would not rebuild key and rule; joblib/loky workers pickle errors.
        return (type(self), (self.key, self.rule, self.case))


class MissingKeyError(ConfigError):
    """A required key is not given."""


class UnknownKeyError(ConfigError):
    """A key no section knows; ``suggestion`` is the nearest known key, if any."""

    def __init__(
        self, key: str, rule: str, case: str | None = None, suggestion: str | None = None
    ) -> None:
        super().__init__(key, rule, case)
        self.suggestion = suggestion

    def __reduce__(self) -> tuple[type[ConfigError], tuple[str, str, str | None, str | None]]:  # type: ignore[override]
        return (type(self), (self.key, self.rule, self.case, self.suggestion))


class MrsweepWarning(UserWarning):
    """A config that runs but does not model what it may seem to (an
    idealised actuator, the as-printed equations, ...)."""


class OutputError(ConfigError):
    """An output directory that cannot be read as one complete, consistent run
    (partial, mixed with another config's parts, or corrupted). ``key`` is the
    directory."""


class OutputPathError(ConfigError):
    """An output path the operating system will not let mrsweep write (a missing
    or read-only directory, a file in the way), found before anything is
    simulated. The command exits 1, as for any OS error; ``key`` is the option
    or config key that named the path."""


class Interrupted(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP arrived: handled like Ctrl-C (finished chunks
    are kept, the manifest says "interrupted"); ``signum`` says which."""

    def __init__(self, signum: int) -> None:
        import signal

        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    def __reduce__(self) -> tuple[type[Interrupted], tuple[int]]:
        return (type(self), (self.signum,))
