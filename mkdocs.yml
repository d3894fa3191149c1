site_name: falcon-twin
site_description: >-
  MuJoCo simulation and digital twin of a Novint Falcon parallel robot, re-optimised to hold a
  TRUS probe for prostate biopsies.
docs_dir: docs
site_dir: site
strict: true
repo_name: falcon-twin

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo

nav:
  - Home: index.md
  - Model: model.md
  - Control and experiments: control.md
  - Firmware:
      - Firmware and hardware backend: firmware.md
      - Firmware reference: firmware-reference.md
      - Protocol: protocol.md
  - Digital twin: twin.md
  - Guidance: guidance.md
  - Environments and tuning: envs.md
  - Optimisation: optimisation.md
  - Benchmarks: benchmarks.md
  - Errata: errata.md
  - Design notes: design.md
  - API reference:
      - api/index.md
      - Parameters: api/params.md
      - Kinematics: api/kinematics.md
      - Dynamics: api/dynamics.md
      - Workspace and regions: api/workspace.md
      - Drive and sensing: api/drive.md
      - Model: api/model.md
      - Plant: api/plant.md
      - Backends: api/backends.md
      - Logs: api/logs.md
      - Project files: api/resources.md
      - Control: api/control.md
      - Experiments: api/experiments.md
      - Environments: api/envs.md
      - Guidance: api/guidance.md
      - Optimisation: api/optimize.md
      - Point cloud: api/data.md
      - Digital twin: api/twin.md

hooks:
  - scripts/mkdocs_hooks.py  # ERRATA citations link to the errata page

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

plugins:
  - search
  - include-markdown
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2
            merge_init_into_class: true

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
