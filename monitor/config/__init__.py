"""Configuration: YAML -> validated, frozen config objects (design 06-service.md 6.3)."""
