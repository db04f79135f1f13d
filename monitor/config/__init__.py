"""Configuration: YAML -> validated, frozen config objects."""
