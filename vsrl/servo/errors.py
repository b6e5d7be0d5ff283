"""The one error of a task config: :class:`ConfigError` names the file, the key and the value
(``vsrl.run`` and the other commands exit 2 on it)."""

from __future__ import annotations

from typing import Any

#: ``value`` of a ConfigError for a key that is missing (the message then shows no value).
MISSING = object()


class ConfigError(ValueError):
    """A task config is invalid; the message names the file, the key path and the value.

    ``origin`` says where the value came from when that is not the file itself, e.g.
    ``"from --set"``: ``"tasks/x.toml: scene.width = 100 (from --set): ..."``. ``related``: the
    other keys whose values take part in a check across keys (``vsrl.servo.config.blame``
    re-points the error at the one the user set). ``message`` is the reason alone (without
    file, key and value), to raise the error again elsewhere."""

    def __init__(self, message: str, source: str = "<config>", key: str = "", value: Any = None,
                 origin: str = "", related: tuple[str, ...] = ()):
        self.source, self.key, self.value, self.message = source, key, value, message
        self.origin, self.related = origin, tuple(related)
        note = f" ({origin})" if origin else ""
        if not key:
            where = f"{source}: "
        elif value is MISSING:
            where = f"{source}: {key}{note}: "
        else:
            where = f"{source}: {key} = {value!r}{note}: "
        super().__init__(where + message)
