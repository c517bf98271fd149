# The reference documentation (`make docs`: built with --strict, so a broken link or anchor fails).
site_name: fjr — robust voltage control of a flexible-joint robot
docs_dir: docs
site_dir: build/docs
use_directory_urls: false
theme:
  name: mkdocs
nav:
  - Home: index.md
  - Specification (SPEC): spec.md
  - Driver contract: contract.md
  - Nodes and parameters: nodes.md
  - Controller manager: manager.md
  - Python API: python_api.md
  - The law on hardware: hardware_law.md
  - Scenarios and overrides: scenarios.md
  - Results: results.md
  - Robots: robots.md
  - Performance: performance.md
  - Safety: safety.md
  - Packages: packages.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
markdown_extensions:
  - tables
  - toc:
      permalink: true
