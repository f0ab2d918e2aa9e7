site_name: iwvi
site_description: Offline Bayesian model-based RL with importance-weighted variational inference, as TorchRL components
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  griffe_docstrings.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    scheme: default

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - Tutorials:
      - Compose the modules in your own TorchRL pipeline: tutorials/torchrl-pipeline.md
      - Bring your own task family and dataset: tutorials/custom-task.md
      - Run your own family through the main job: tutorials/main-job.md
      - Your own MuJoCo family: tutorials/mujoco-family.md
      - Watch a run on wandb: tutorials/wandb.md
      - Your own phase in the MM loop: tutorials/phases.md
  - Design:
      - Architecture: architecture.md
      - Deviations from the paper: deviations.md
  - How-to:
      - Sweeps on one machine or a Ray cluster: how-to/sweeps.md
  - Results:
      - Results at a glance: results.md
      - Table 1 at each preset: results/table1.md
      - Policy evaluation: results/policy-evaluation.md
      - Covariate shift: results/covariate-shift.md
      - The MM test and more outer iterations: results/mm-test.md
      - HalfCheetah and its ablations: results/halfcheetah.md
      - Peers: results/peers.md
      - Model studies: results/model-studies.md
      - Archive: results/archive.md
      - Performance: performance.md
  - API reference:
      - iwvi.tasks: reference/tasks.md
      - iwvi.data: reference/data.md
      - iwvi.models: reference/models.md
      - iwvi.objectives: reference/objectives.md
      - iwvi.envs: reference/envs.md
      - iwvi.planning: reference/planning.md
      - iwvi.trainers: reference/trainers.md
      - iwvi.evaluation: reference/evaluation.md
      - iwvi.peers: reference/peers.md
      - iwvi.config: reference/config.md
      - iwvi.utils: reference/utils.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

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
              warn_missing_types: false
            extensions:
              - docs/griffe_docstrings.py:IwviDocstrings
            show_if_no_docstring: true
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            heading_level: 2
