"""The experiment runner: TOML configs into frozen dataclasses, run
directories and the ``rbx`` command.
"""

from ._cli import console_main as console_main
from ._cli import main as main
from ._config import ConfigError as ConfigError
from ._config import from_dict as from_dict
from ._config import option as option
from ._config import step_count as step_count
from ._config import to_dict as to_dict
from ._context import Context as Context
from ._rundir import Run as Run
