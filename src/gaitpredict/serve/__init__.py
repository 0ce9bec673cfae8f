"""The browser app: ``gaitpredict serve`` (docs/serve.md)."""
