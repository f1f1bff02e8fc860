# The documentation site: `make docs` builds it into site/ with --strict (every warning is an error).
site_name: flexarm
site_description: An adaptive-control benchmark suite for a single-link flexible arm under gravity with a changing payload
strict: true
exclude_docs: |
  _griffe/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  font: false  # no fonts fetched from outside

nav:
  - Home: index.md
  - Model and assumptions: model.md
  - Scenarios and tiers: tiers.md
  - The rig tier: rig.md
  - Environment: environment.md
  - Estimators: estimators.md
  - Controllers: controllers.md
  - Benchmarks:
      - benchmarks.md
      - Results: results.md
      - Estimator scores: estimator_scores.md
  - Reinforcement learning: rl.md
  - Performance: performance.md
  - Running on a cluster: cluster.md
  - API reference:
      - flexarm_env: api/flexarm_env.md
      - estimators: api/estimators.md
      - controllers: api/controllers.md

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            extensions:
              - docs/_griffe/sphinx_roles.py
            show_submodules: true
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            heading_level: 2
