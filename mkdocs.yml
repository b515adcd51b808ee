site_name: contiplan
site_description: Collision-free motion planning (BAS-APF) and cable-length commands for cable-driven continuum robots
repo_url: ""
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - Reference:
      - The scenario format: scenario-format.md
      - Commands (options, JSON output, exit statuses): commands.md
  - Guides:
      - Executing a plan (body, margin, compensation): compensation.md
      - Driving a robot (protocol and files): protocol.md
      - Moving obstacles (online replanning): dynamic.md
      - Insertion and follow-the-leader: follow-the-leader.md
      - Extending contiplan (shapes, planners, potential terms): extending.md
      - Planning as a service (contiplan serve): serve.md
      - Calibration (fit the model to the robot): calibration.md
  - API reference:
      - Robot and body: api/robot.md
      - Obstacles and potential: api/scene.md
      - Problems and planners: api/planning.md
      - Trajectories: api/trajectories.md
      - Scenarios, records and files: api/io.md
      - Benchmarks: api/bench.md
      - Controllers and physics: api/control.md
      - Moving obstacles: api/dynamic.md
      - Planning service and client: api/service.md
      - Calibration: api/calibration.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
