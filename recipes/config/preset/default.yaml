# @package _global_
# preset=default: this project's measured choices, i.e. iwvi.config.RunConfig's defaults
# (docs/deviations.md, "Presets": the preset=default column). Nothing to override.
preset: default
