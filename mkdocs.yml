site_name: md3d (ManipDreamer3D)
site_description: Occupancy-aware 3D trajectory planning and trajectory-conditioned robot manipulation video synthesis
docs_dir: docs
site_dir: site
strict: true
repo_name: md3d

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
  - Sampling: sampling.md
  - The app: app.md
  - Perception: perception.md
  - Perception on real frames: perception_real.md
  - Planning: planning.md
  - Models and training: training.md
  - Data and curation: data.md
  - Evaluation: evaluation.md
  - Results: results.md
  - Data safety and trust: safety.md
  - Benchmarks: benchmarks.md
  - Architecture: architecture.md
  - API reference:
      - md3d.planning: api/planning.md
      - md3d.perception: api/perception.md
      - md3d.latent_edit: api/latent_edit.md
      - md3d.models: api/models.md
      - md3d.data: api/data.md

not_in_nav: |
  results_notes.md

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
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
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_submodules: false
            members_order: source
            filters: public
            show_signature_annotations: true
            separate_signature: true
