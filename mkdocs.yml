site_name: visadapt
site_description: Passivity-based adaptive visual servoing (H. Wang) for any URDF arm, on Pinocchio
docs_dir: docs
strict: true
exclude_docs: |
  hooks/
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - docs/hooks/cli_reference.py
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            heading_level: 2
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The math: math.md
  - Reproducing the paper: paper.md
  - Your own arm: own-arm.md
  - The servo loop: servo.md
  - On your robot: on_robot.md
  - Vision in the loop: vision.md
  - Robust mode: robust.md
  - The sensing envelope: envelope.md
  - Comparison with baselines: comparison.md
  - Performance: performance.md
  - Reliability: reliability.md
  - Outputs: outputs.md
  - Scenario file reference: scenario.md
  - CLI reference: cli.md
  - API reference: api.md
  - Changelog: changelog.md
