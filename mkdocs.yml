site_name: rcnf-gym
site_description: Runtime anomaly detection for robot manipulation (RC-NF, LIBERO-Anomaly-10) as gymnasium environments and wrappers
docs_dir: docs
site_dir: site
use_directory_urls: false   # the built site opens from site/index.html without a server
strict: true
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
    - search.highlight

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Environments: environments.md
      - Anomalies: anomalies.md
      - Monitoring and recovery: monitoring.md
      - Detectors: detectors.md
      - Deployment: deployment.md
      - A learned policy in the loop: policies.md
      - Data format: data.md
      - Evaluation: evaluation.md
      - Extending: extending.md
  - CLI reference: cli.md
  - Performance: performance.md
  - Results: results.md
  - Experiments:
      - experiments/index.md
      - Longer training: experiments/longer-training.md
      - RCPQNet width per task: experiments/width.md
      - Scores relative to similar robot states: experiments/state-reference.md
      - Where Gripper Open is lost: experiments/gripper-open.md
      - Score smoothing and a common scale: experiments/score-smoothing.md
      - One shared RC-NF or one per task: experiments/shared-vs-per-task.md
      - The task embedding (supplementary): experiments/task-embedding.md
      - RCPQNet width on Fetch: experiments/fetch-width.md
      - The context monitor: experiments/context-monitor.md
  - API reference:
      - api/index.md
      - Environments: api/envs.md
      - Anomalies: api/anomalies.md
      - Wrappers: api/wrappers.md
      - Monitoring core: api/monitoring.md
      - Detectors: api/detectors.md
      - Policies: api/policies.md
      - Data: api/data.md
      - Evaluation: api/eval.md
      - Experiments: api/experiments.md
      - Errors: api/errors.md
  - Changelog: changelog.md

exclude_docs: |
  gen_cli_reference.py
  griffe_doctest.py

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            # static analysis (griffe) only: nothing is imported, so no torch or MuJoCo at build time
            allow_inspection: false
            extensions:
              - docs/griffe_doctest.py:DoctestFence
            docstring_style: google
            docstring_options:
              # the docstrings document grouped parameters ("a / b: ...") and untyped ones
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
