"""The scenario presets shipped with uavho (``<name>.toml``), installed as ``uavho.scenarios``."""
