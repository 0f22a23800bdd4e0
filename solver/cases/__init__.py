"""Case files: schema, validation, running."""
