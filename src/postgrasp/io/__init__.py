"""Config files, result files and logs."""

from .config import config_from_dict, config_to_dict, dump_config, load_config, loads_config

__all__ = ["config_from_dict", "config_to_dict", "dump_config", "load_config", "loads_config"]
