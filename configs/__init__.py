"""The presets shipped with han, as package data: `default.toml`, `conditions/*.toml` (one file per
named controller), `tasks/*.toml` (the paper's settings per task), `suites/*.toml` (the paper's
studies) and `paper/*.toml` (the paper's tables, for comparison). `engine.config.CONFIG_DIR` is this
folder, in a checkout and in an installed wheel alike."""
