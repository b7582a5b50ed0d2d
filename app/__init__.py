"""Expression cloning: the application's packages (see the README's "Floor plan")."""

#: The product's version (``python main.py --version``); the same as pyproject.toml's.
__version__ = "0.1.0"
