"""trackplan's edge: the FastAPI service, pydantic schemas, the map store and the CLI."""
