"""The ``torchfem`` command line: parses, wires designs to fabrication, prints, exits."""
