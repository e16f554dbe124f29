# The documentation site: `make docs` builds it into site/ with warnings as errors
# (`mkdocs build --strict`: a broken link, a missing anchor or a reference mkdocstrings cannot
# resolve fails the build). docs/hooks.py fills the generated reference tables.
site_name: agvsim
site_description: Physics-in-the-loop closed-loop simulator of a fish-eye vision-guided tracked AGV
docs_dir: docs
site_dir: site
strict: true

exclude_docs: |
  hooks.py
  __pycache__/

# Tables that a page links to (the error budget's), not pages of their own.
not_in_nav: |
  fidelity/*.md

hooks:
  - docs/hooks.py

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      primary: indigo

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # "a, b: ..." documents several parameters at once; the signature has the types.
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 3
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]

# A new page: add its file under docs/ and one line here (a page left out of the nav fails the
# strict build as an omitted file).
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Scenario files: scenarios.md
      - Command line: cli.md
      - The camera and the sensors: camera.md
      - Gymnasium environments: envs.md
      - Sweeps and tuning: sweeps.md
      - The tuning metric, resume and PostgreSQL: tuning.md
      - RL baselines: rl.md
      - Watching runs: watching.md
      - ROS 2 bags: ros2.md
      - Faults and robustness: faults.md
      - Appearance: appearance.md
      - The reality gap: reality.md
      - Identifying the tracks: identification.md
  - Results:
      - Paper reproduction (Fig. 13): paper_reproduction.md
      - Fidelity and the error budget: fidelity.md
      - Robustness table: robustness.md
      - RL baseline result: rl_baseline.md
      - Steering laws compared: controllers.md
      - Performance: performance.md
  - Reference:
      - Architecture: architecture.md
      - Python API: api.md
  - Contributing: contributing.md
