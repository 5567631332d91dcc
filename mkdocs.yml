site_name: sb3-cdcem
site_description: >-
  Safe model-based reinforcement learning for Stable-Baselines3: MPC with a constrained differentiable
  cross-entropy method (MPC-CDCEM), MPC-CEM, CPO and PPO-Lagrangian.
docs_dir: docs
site_dir: site
strict: true
# build tooling (the griffe extension below, the module-path check), not pages
exclude_docs: |
  griffe_rst_roles.py
  check_module_paths.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.inlinehilite

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/griffe_rst_roles.py:RstRoles
            docstring_style: sphinx
            docstring_options:
              # a :param: of a parameter that is not in the signature is a mistake worth failing on
              warn_unknown_params: true
            docstring_section_style: table
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2

validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Algorithms:
      - MPC-CDCEM: algorithms/mpc_cdcem.md
      - Planner options: algorithms/planner_options.md
      - MPC-CEM: algorithms/mpc_cem.md
      - CPO: algorithms/cpo.md
      - PPO-Lagrangian: algorithms/ppo_lagrangian.md
  - Environments: envs.md
  - Building model: building.md
  - LML projection: lml.md
  - Training with rl-zoo3: zoo.md
  - Tuning: tuning.md
  - Metrics glossary: metrics.md
  - Results:
      - Overview: results.md
      - Point-Goal: results_point_goal.md
      - Building: results_building.md
  - API reference:
      - Algorithms: api/algorithms.md
      - Planning: api/planning.md
      - Models: api/models.md
      - MPC machinery: api/mpc.md
      - On-policy machinery: api/on_policy.md
      - Common: api/common.md
      - Environments: api/envs.md
      - rl-zoo3 integration: api/zoo.md
