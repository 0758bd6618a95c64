"""Monte Carlo sweeps from a TOML config: `contforce sweep` and its Python API."""

from ._config import (
    CASE_KEYS as CASE_KEYS,
    ConfigError as ConfigError,
    SWEEP_KEYS as SWEEP_KEYS,
    SweepConfig as SweepConfig,
    build_robot as build_robot,
    default_config_text as default_config_text,
    load_config as load_config,
    parse_config as parse_config,
)
from ._run import initialize_distributed as initialize_distributed
from ._run import run_sweep as run_sweep
from ._command import PARSER as PARSER, add_arguments as add_arguments, run as run
from ._run import Prepared as Prepared
from ._progress import Heartbeat as Heartbeat, ProgressLines as ProgressLines
