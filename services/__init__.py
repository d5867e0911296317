"""graspling services: one package each, each a thin bus adapter over plain logic."""
