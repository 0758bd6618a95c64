"""The applications layer: what every command (`sweep`, `estimate`, `sensors`,
`figures`) needs, written once. Reading and validating a TOML config
(`ConfigError` naming the key), the registry of models (`[robot] model = …`) and
filters with their keys (defaults read from the classes), and files written
atomically into a checked `--out` folder. No command reaches into another's
private module: each uses these."""

from ._config import (
    ConfigError as ConfigError,
    check_type as check_type,
    matrix as matrix,
    parse_toml as parse_toml,
    read_text as read_text,
    reject_unknown as reject_unknown,
    table as table,
)
from ._cases import (
    MATRIX_KEYS as MATRIX_KEYS,
    Case as Case,
    case_keys as case_keys,
    check_case_value as check_case_value,
    resolve_case as resolve_case,
)
from ._parameters import (
    PARAMETER_KEYS as PARAMETER_KEYS,
    TRUTH_KEYS as TRUTH_KEYS,
    parameter as parameter,
    parse_parameter_tables as parse_parameter_tables,
    truth_coordinates as truth_coordinates,
)
from ._uncertainty import (
    TREATMENTS as TREATMENTS,
    UNCERTAINTY_KEYS as UNCERTAINTY_KEYS,
    UncertainModels as UncertainModels,
    check_treatment as check_treatment,
    parse_uncertainty as parse_uncertainty,
    treated_filter as treated_filter,
    uncertain_models as uncertain_models,
)
from ._io import (
    atomic_write as atomic_write,
    check_out_dir as check_out_dir,
    check_row as check_row,
    parse_number as parse_number,
    read_csv as read_csv,
)
from ._registry import (
    FILTER_KEYS as FILTER_KEYS,
    FILTERS as FILTERS,
    MODELS as MODELS,
    ModelEntry as ModelEntry,
    build_filter as build_filter,
    build_model as build_model,
    class_default as class_default,
    fill_filter_defaults as fill_filter_defaults,
    model_entry as model_entry,
    parse_robot as parse_robot,
    register_model as register_model,
    sensor_covariance as sensor_covariance,
    sensor_keys as sensor_keys,
    signature_defaults as signature_defaults,
)
