"""Small shared helpers: atomic file output, CLI error reporting, seeding."""
