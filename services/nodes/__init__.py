"""The agent's processes, one package per process: ``saguri run <name>`` runs
``services.nodes.<name>.main(argv)``."""
