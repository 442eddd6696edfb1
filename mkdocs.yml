site_name: nrm — individual N-repetition maximum
site_description: Predicting a patient's N-repetition maximum from an isometric MVC, with FMI 2.0 co-simulation FMUs
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Device engineers: device-engineers.md
  - Clinics: clinics.md
  - Analysts: analysts.md
  - The model: model.md
  - Contributors: contributors.md
  - FMU reference:
      - LumbarExtensor: fmu/lumbar-extensor.md
      - TrainerDevice: fmu/trainer-device.md
      - ActivationController: fmu/activation-controller.md
      - SSP packages: fmu/ssp.md
      - The native bridge: fmu/native-bridge.md
  - Allowed values: limits.md
  - Bad inputs: bad-inputs.md
  - API reference: api.md
extra_css:
  - stylesheets/extra.css
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.arithmatex:
      generic: true
      inline_syntax: ["round"]
      block_syntax: ["dollar"]
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            heading_level: 3
            members_order: source
            filters: ["!^_"]
validation:
  links:
    not_found: warn
    anchors: warn
exclude_docs: |
  hooks.py
