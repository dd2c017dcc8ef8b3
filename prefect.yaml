# Prefect deployments of the project's flows (see docs/orchestration.md, "From the Prefect UI").
# Parameters left out here are resolved inside the flow at run time, so no machine path is baked in.
name: adaptigraph
prefect-version: 3.9.4

build: null
push: null
pull: null

deployments:
  - name: sweep
    description: Every stage of an experiment spec for every material and seed; cached stages are reused.
    entrypoint: flows/sweep.py:sweep
    parameters:
      spec_file: experiments/quick.yaml   # relative to the worker's working directory (the project)
    work_pool:
      name: adaptigraph
  - name: generate-stage
    description: The generate stage of a spec alone.
    entrypoint: flows/sweep.py:stage
    parameters: {stage: generate, spec_file: experiments/quick.yaml}
    work_pool:
      name: adaptigraph
  - name: train-stage
    description: The train stage of a spec; its data come from the cache (generated when missing).
    entrypoint: flows/sweep.py:stage
    parameters: {stage: train, spec_file: experiments/quick.yaml}
    work_pool:
      name: adaptigraph
  - name: evaluate-stage
    description: The evaluate stage of a spec on cached data and models.
    entrypoint: flows/sweep.py:stage
    parameters: {stage: evaluate, spec_file: experiments/quick.yaml}
    work_pool:
      name: adaptigraph
  - name: estimate-stage
    description: The estimate stage of a spec on cached data and models.
    entrypoint: flows/sweep.py:stage
    parameters: {stage: estimate, spec_file: experiments/quick.yaml}
    work_pool:
      name: adaptigraph
  - name: plan-stage
    description: The plan stage of a spec (closed-loop MPPI per material, its planning section) on the cached model.
    entrypoint: flows/sweep.py:stage
    parameters: {stage: plan, spec_file: experiments/quick-two.yaml}
    work_pool:
      name: adaptigraph
  - name: discover-stage
    description: The discover stage of a spec (its discovery.measurements) on the cached model.
    entrypoint: flows/sweep.py:stage
    parameters: {stage: discover, spec_file: experiments/quick.yaml}
    work_pool:
      name: adaptigraph
  - name: generate
    description: Simulate (or reuse from cache) a data set for one material and profile.
    entrypoint: flows/generate.py:generate
    parameters:
      material: rope
      profile: quick
      seed: 0
    work_pool:
      name: adaptigraph
  - name: train
    description: Data (cached), then one trained model variant registered in MLflow.
    entrypoint: flows/models.py:train
    parameters:
      material: rope
      profile: quick
      variant: ours
    work_pool:
      name: adaptigraph
  - name: evaluate
    description: Held-out comparison of a model with the paper's baselines (pass model=models:/NAME/VERSION).
    entrypoint: flows/models.py:evaluate
    work_pool:
      name: adaptigraph
  - name: estimate
    description: Few-shot property estimation of every object in a measurement file.
    entrypoint: flows/estimation.py:estimate
    work_pool:
      name: adaptigraph
  - name: plan
    description: Closed-loop MPPI planning with a model adapted to each object (pass model, material, task).
    entrypoint: flows/planning.py:plan
    work_pool:
      name: adaptigraph
  - name: demo
    description: The main job - quick rope data, the model and its baseline, the comparison.
    entrypoint: flows/models.py:demo
    parameters:
      material: rope
      profile: quick
    work_pool:
      name: adaptigraph
  - name: compare
    description: A model against measurements (pass model= and measurements=), its own test data as the null.
    entrypoint: flows/discovery.py:compare
    work_pool:
      name: adaptigraph
  - name: diagnose
    description: Compare, then rank the material's declared effects by how much of the mismatch each explains.
    entrypoint: flows/discovery.py:diagnose
    work_pool:
      name: adaptigraph
  - name: discover
    description: compare -> diagnose -> add the effect -> regenerate, retrain -> compare, one MLflow parent run.
    entrypoint: flows/discovery.py:discover
    parameters:
      profile: quick
    work_pool:
      name: adaptigraph
