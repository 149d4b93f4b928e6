"""Controllers: the protocol (:mod:`.base`), the paper's field controller (:mod:`.field`), and
loading a user's controller by name (:mod:`.loader`). See docs/controllers.md."""

from .base import CommandError, Controller, ControllerError, TeamState, check_command  # noqa: F401 (re-exported)
from .field import FieldController  # noqa: F401 (re-exported)
