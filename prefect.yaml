# Prefect deployments of the project's flows (see README, "From the Prefect UI").
# Parameters left out here are resolved inside the flow at run time, so no machine path is baked in.
name: adaptigraph
prefect-version: 3.9.4

build: null
push: null
pull: null

deployments:
  - name: generate
    description: Simulate (or reuse from cache) a data set for one material and profile.
    entrypoint: flows/generate.py:generate
    parameters:
      material: rope
      profile: quick
      seed: 0
    work_pool:
      name: adaptigraph
