site_name: quadgen
site_description: A quadrotor plant model you can trust, from first principles and a parameter file (SymPy, CasADi, C).
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

# The hooks generate the reference pages from the code (docs/hooks.py says how).
hooks:
  - docs/hooks.py

exclude_docs: |
  hooks.py
  __pycache__/

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [docs]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # build/api-src/quadgen/ links model/, codegen/, sims/ and sims/gym (made by docs/hooks.py),
          # so that griffe finds the namespace package quadgen and its four subpackages.
          paths: [build/api-src]
          options:
            docstring_style: numpy
            # The docstrings follow numpydoc loosely (units in brackets, prose after a parameter
            # list); griffe's warnings about that are about style, not about the docs.
            docstring_options:
              warnings: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            heading_level: 3

nav:
  - Home: index.md
  - Tutorials:
      - Your first model: tutorials/first-model.md
      - Your own vehicle: tutorials/own-vehicle.md
  - How-to guides:
      - Embed the C in firmware: how-to/embed-c.md
      - Any multirotor, PX4 geometry, failures: how-to/airframes.md
      - Export an FMU: how-to/fmu.md
      - MATLAB, python-control and CasADi: how-to/matlab-python-control.md
      - Runtime parameters and batches: how-to/runtime-parameters.md
      - Monte Carlo on a Dask cluster: how-to/monte-carlo-dask.md
      - Identify your vehicle from flight logs: how-to/identify.md
      - Train a controller (Gymnasium): how-to/gym.md
      - Processor-in-the-loop (Cortex-M4, QEMU): how-to/pil.md
  - Reference:
      - Command line: reference/cli.md
      - Parameter files: reference/parameters.md
      - C API: reference/c-api.md
      - Python API: reference/python-api.md
  - Explanation:
      - Conventions: conventions.md
      - The model's equations: explanation/equations.md
      - Simulation studies: explanation/studies.md
      - How quadgen is verified: explanation/verification.md
      - Benchmarks: explanation/benchmarks.md
