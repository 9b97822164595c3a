"""The one typed experiment schema: strict (unknown keys rejected), units on every field.

A config is loaded once at start (`load_config`), optionally overridden with dotted
``key=value`` pairs, validated as a whole, and then frozen. Every field carries its unit in
``json_schema_extra={"unit": ...}``; `docs/config.md` is generated from the schema
(`dualtele schema --markdown`). The modules: `base` (fields with units, the strict model),
`profiles` (operator intents), `blocks` (simulation and controllers), `runtime` (transport,
Rerun, safety), `schemes` (the control scheme and the schemes' blocks, from their declarations), `workspace`
(whole-config checks), `network` (channel models), `experiment` (the root, its plain form and
hash), `load` (YAML, overrides, validation), `markdown` (the field reference).
"""

from dualtele.config.base import ConfigError, Q, Strict, Vec2
from dualtele.config.blocks import (DEFAULT_DEVICE, DEFAULT_SLAVE_ARM, MAX_TICKS, SINGULAR_SIN, Arm, Delays, Device,
                                    Environment, Impedance, Limits, Master, ObserverCfg, Operator, Output,
                                    SensorNoise, Slave, Timing)
from dualtele.config.experiment import Experiment, base_dir_of, config_hash, dump_yaml, to_plain
from dualtele.config.load import (build_config, load_config, parse_override, read_yaml, set_dotted,
                                  yaml_load)
from dualtele.config.markdown import field_unit, schema_markdown
from dualtele.config.network import DIRECTIONS, DelayModel, GilbertElliott, Link, Loss, Network, direction_key
from dualtele.config.profiles import AxisProfiles, Constant, CsvSamples, Profile, Sine, Step, Waypoints
from dualtele.config.runtime import (ENDPOINT_PROTOCOLS, NodeEndpoints, RerunCfg, Safety, Transport,
                                     endpoint_problem)
from dualtele.config.schemes import SchemeBlocks
from dualtele.config.sampling import read_csv_samples, sample_axes, sample_profile
from dualtele.config.workspace import FieldProblem, check_workspace

__all__ = [
    "ConfigError", "Q", "Strict", "Vec2", "DEFAULT_DEVICE", "DEFAULT_SLAVE_ARM", "MAX_TICKS", "SINGULAR_SIN", "Arm", "Device",
    "Delays", "Environment", "Impedance", "Limits", "Master", "ObserverCfg", "Operator", "Output", "SensorNoise",
    "Slave", "Timing", "Experiment", "base_dir_of", "config_hash", "dump_yaml", "to_plain", "build_config",
    "load_config", "parse_override", "read_yaml", "set_dotted", "yaml_load", "schema_markdown", "field_unit", "AxisProfiles",
    "Constant", "CsvSamples", "Profile", "Sine", "Step", "Waypoints", "ENDPOINT_PROTOCOLS", "NodeEndpoints",
    "RerunCfg", "Safety", "Transport", "endpoint_problem", "SchemeBlocks",
    "FieldProblem", "check_workspace", "sample_profile", "sample_axes", "read_csv_samples",
    "DIRECTIONS", "DelayModel", "GilbertElliott", "Link", "Loss", "Network", "direction_key",
]
