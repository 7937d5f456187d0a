"""Reconstruct-and-unwrap pipelines. They read only what a real camera gives (observed/)."""
