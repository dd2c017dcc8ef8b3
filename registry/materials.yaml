# The one place where materials are declared. Loaded with yaml.safe_load and validated
# by registry/schema.py. Adding a property or an effect to a material is an edit here:
# move a name between `effects` and `properties` (giving it bounds, a range and a
# sampling law) and every stage picks it up. Units are SI.
version: 1
materials:
  rope:
    description: >-
      Rope on a table pushed by a vertical stick. PBD stretch, contacts and Coulomb
      table friction, explicit discrete-rod bending force.
    simulator: taichi_rope
    tool: {kind: stick, radius: 0.01, particles: 1}
    particles:
      simulated: 40      # 0.6-0.8 cm segments: fine enough for bending, cheap enough for 1000 episodes
      recorded: 30       # farthest-point sampled, identities fixed per episode (the paper keeps <= 100)
    properties:
      stiffness:
        unit: N*m^2
        description: bending stiffness EI
        bounds: [1.0e-6, 1.0e-1]
        range: [1.0e-5, 5.0e-3]   # above ~5e-3 a 30 cm rope pushes like a rigid rod
        sampling: log_uniform
    effects:
      table_friction:
        unit: "1"
        description: Coulomb friction coefficient between rope and table (static = kinetic)
        default: 0.5
        range: [0.05, 1.5]
        bounds: [0.0, 3.0]
        separated_by: >-
          fast pushes: after the stick stops the rope slides v^2/(2 mu g), which no bending stiffness mimics;
          at slow speed friction and bending trade off (only EI/(mu m g) matters)
        separated_by_speeds: 3.0   # from damping: at one speed a drag and a friction coefficient trade off
      mass:
        unit: kg
        description: total mass of the rope
        default: 0.02
        range: [0.005, 0.1]
        bounds: [0.001, 1.0]
        separated_by: >-
          no push: every force on the rope but bending acts per unit mass (gravity, table friction,
          damping; the stick is a moving constraint), so only EI/m enters its motion, at any speed, and
          the fitted stiffness absorbs a hidden mass exactly (EI/m kept); weigh the rope
        absorbed_by: stiffness   # tests/sim/test_rope_scene.py: doubling EI and m together changes nothing
      damping:
        unit: 1/s
        description: linear velocity damping (air drag and internal losses)
        default: 1.0
        range: [0.0, 20.0]
        bounds: [0.0, 100.0]
        separated_by: "pushes at two speeds: drag grows with speed, Coulomb friction does not"
        separated_by_speeds: 3.0   # bench/bench_discovery.py's protocol pushes at 0.1 and 0.5 m/s (x5)
      table_tilt:
        unit: rad
        description: table tilt about the y axis; positive tilts gravity towards +x
        default: 0.0
        range: [-0.35, 0.35]
        bounds: [-0.6, 0.6]
        separated_by: "pushes in opposite directions along x: the downhill drift keeps its sign"
    geometry:
      length: {unit: m, description: rope length, bounds: [0.05, 1.0], range: [0.25, 0.30]}
      radius: {unit: m, description: rope radius (half thickness), bounds: [0.001, 0.02], range: [0.004, 0.006]}
      curvature: {unit: 1/m, description: amplitude of the initial curvature, bounds: [0.0, 50.0], range: [0.0, 12.0]}
    interaction:
      sampler: push_through
      push_length: [0.08, 0.15]
      start_clearance: 0.02
      tool_speed: 0.1
      settle_time: 0.5
      frame_rate: 30
      workspace: [-0.35, 0.35, -0.225, 0.225]   # 70 cm x 45 cm table
    steps:
      tool_travel: 0.015
    graph:
      object_radius: 0.05      # the original rope graph had r = 5 cm, k = 10; with k = 6 (3 cm of rope either
      object_neighbours: 6     # side) a quick model trains 16% and estimates 25% faster, and ranked 40 + 40
                               # fresh ropes' stiffness at Spearman 0.93 / 0.92 against 0.89 / 0.91 (measured)
      tool_radius: 0.04        # stick radius + rope radius + up to one step of travel
      tool_neighbours: 10
    estimation:
      cost: chamfer            # point sets without correspondence: Chamfer between outcomes
    tasks:
      straighten:
        description: lay the rope straight at a target pose (the paper's rope straightening)
        target: straight_line
        cost: chamfer
        threshold: 0.01          # m of Chamfer
        move: [0.0, 0.08]
        turn: [-0.8, 0.8]
    profiles:
      # training: the budget of a model trained on the profile's data (TrainConfig fields); model: its size
      tiny: {description: "tests: seconds", episodes: 4, pushes: 2,
             training: {epochs: 1, batch_size: 8}, model: {hidden: 16, propagation_steps: 1, mlp_layers: 1}}
      small: {description: "discovery tests: a model that learns something in a minute", episodes: 16, pushes: 3,
              training: {epochs: 6}, model: {hidden: 24, propagation_steps: 2, mlp_layers: 1}}
      # quick: ~21 min, two variants side by side a core each (at 8 epochs the validation loss still fell ~7%
      # an epoch: 3.14 at 8, 2.06 at 20); paper: ~2 h per model, two side by side
      quick: {description: "demo: minutes", episodes: 200, pushes: 5, training: {epochs: 20, threads: 1}}
      paper: {description: "the paper's scale", episodes: 1000, pushes: 5, training: {epochs: 30, threads: 1}}

  box:
    description: >-
      Rigid box on a table pushed by a vertical stick (pymunk, top-down). The table's support
      friction is spread over the base by pressure weights whose first moment is the centre of
      pressure.
    simulator: pymunk_box
    rigid: true          # the model predicts its rigid motion only
    point: [cop_x, cop_y]   # the CoP as a point on the box: the numbers alone do not say which end is corner 0
    tool: {kind: stick, radius: 0.01, particles: 1}
    particles:
      simulated: 77      # an 11 x 7 grid over the top face, the 4 top corners first (the spec's box rules)
      recorded: 77       # every one: the corners must stay first, in order
    properties:
      cop_x:
        unit: "1"
        description: centre of pressure along corner 0 -> 1 (the long side), divided by that side
        bounds: [-0.42, 0.42]     # inside the support grid's outermost points (+-0.43)
        range: [-0.4, 0.4]
        sampling: uniform
      cop_y:
        unit: "1"
        description: centre of pressure along corner 1 -> 2 (the short side), divided by that side
        bounds: [-0.42, 0.42]
        range: [-0.4, 0.4]
        sampling: uniform
    effects:
      table_friction:
        unit: "1"
        description: Coulomb friction coefficient between box and table
        default: 0.3
        range: [0.1, 0.8]
        bounds: [0.0, 2.0]
        separated_by: >-
          fast pushes: after the stick stops the box slides v^2/(2 mu g); under slow pushes a uniform
          table friction scales every support force alike and changes no motion
        separated_by_speeds: 3.0
      stick_friction:
        unit: "1"
        description: Coulomb friction coefficient between the stick and the box's sides
        default: 0.2
        range: [0.0, 0.8]
        bounds: [0.0, 2.0]
        separated_by: "pushes that meet a side obliquely: a sticky stick carries the box along, a smooth one slides"
      mass:
        unit: kg
        description: mass of the box
        default: 0.5
        range: [0.2, 1.0]
        bounds: [0.01, 10.0]
        separated_by: >-
          no push: the stick moves as commanded and every other force on the box (friction, the tilt's
          weight, inertia) scales with its mass, so the motion does not depend on it; weigh the box
        invisible: true   # tests/sim/test_box.py: 0.2 and 1 kg boxes move identically, slow or fast
      damping:
        unit: 1/s
        description: linear and angular velocity damping
        default: 0.0
        range: [0.0, 10.0]
        bounds: [0.0, 100.0]
        separated_by: "pushes at two speeds: drag grows with speed, Coulomb friction does not"
        separated_by_speeds: 3.0
      table_tilt:
        unit: rad
        description: table tilt about the y axis; positive tilts gravity towards +x
        default: 0.0
        range: [-0.25, 0.25]    # a box on mu 0.3 starts to slide at 0.29 rad
        bounds: [-0.6, 0.6]
        separated_by: "pushes in opposite directions along x: the downhill drift keeps its sign"
    geometry:
      length: {unit: m, description: "one side of the top face; the longer of length and width is the long side", bounds: [0.05, 0.5], range: [0.15, 0.30]}
      width: {unit: m, description: the other side of the top face, bounds: [0.02, 0.5], range: [0.05, 0.20]}
      height: {unit: m, description: height of the top face above the table, bounds: [0.01, 0.3], range: [0.03, 0.08]}
    interaction:
      sampler: push_through
      push_length: [0.08, 0.15]
      start_clearance: 0.037   # from particle centres <= 3.3 cm apart: the stick's surface starts >= 2 cm from the box
      tool_speed: 0.1
      settle_time: 0.5
      frame_rate: 30
      workspace: [-0.5, 0.5, -0.4, 0.4]   # 1 m x 80 cm: a box up to 30 cm long, pushed up to 15 cm at a time, stays within reach of a push over 5 pushes (on 70 cm x 45 cm some fell off the edge)
    steps:
      tool_travel: 0.015
    graph:
      object_radius: 0.05
      object_neighbours: 6
      tool_radius: 0.04
      tool_neighbours: 10
    estimation:
      cost: corner_mse         # correspondence: the corners are the same points in every frame
      horizon: 1               # one model step from every third observed step: 77 points a step make a
      stride: 3                # box 2.6 times a rope; on 20 boxes of data seed 424242 (3 pushes) horizon/stride
      # 1/3 erred 0.27 (mean |CoP error|) in 1.1 s, 2/3 0.27 in 1.8 s, 1/1 0.32 in 2.5 s, 1/2 0.33, 2/4 0.33,
      # 3/6 0.40 (bench/README.md, "The box's centre of pressure")
    tasks:
      push_to_pose:
        description: push the box to a target pose (the paper's box pushing)
        target: rigid_pose
        cost: mse
        threshold: 4.0e-4        # m^2 over the particles: 2 cm RMS
        move: [0.05, 0.15]
        turn: [-0.8, 0.8]
    profiles:
      tiny: {description: "tests: seconds", episodes: 4, pushes: 2,
             training: {epochs: 1, batch_size: 8}, model: {hidden: 16, propagation_steps: 1, mlp_layers: 1}}
      small: {description: "discovery tests: a model that learns something in a minute", episodes: 16, pushes: 3,
              training: {epochs: 6}, model: {hidden: 24, propagation_steps: 2, mlp_layers: 1}}
      quick: {description: "demo: minutes", episodes: 200, pushes: 5, training: {epochs: 20, threads: 1}}
      paper: {description: "the paper's scale", episodes: 1000, pushes: 5, training: {epochs: 30, threads: 1}}

  cloth:
    description: >-
      Square cloth on a table, grasped at a point by a gripper, lifted, dragged and released (taichi).
      XPBD stretch and shear plus an explicit bending force, all driven by the bending rigidity; table
      contact with Coulomb friction; hashed self-collision.
    simulator: taichi_cloth
    planar: false        # lifted by the gripper: no gate towards a planar rigid motion in the model
    tool: {kind: gripper, radius: 0.005, particles: 2}   # two fingertips 1 cm apart across the drag
    particles:
      simulated: 400     # a 20 x 20 grid: 1.1-1.6 cm between particles on a 20-30 cm cloth
      recorded: 100      # farthest-point sampled, identities fixed per episode
    properties:
      stiffness:
        unit: N*m
        description: >-
          bending rigidity per unit width; the stretch and shear compliances follow it on a log scale
          (sim/cloth.py: 1e-4 and 1e-1 m/N at 1e-6 N*m, 1e-7 and 1e-4 m/N at 3e-4 N*m)
        bounds: [1.0e-7, 3.0e-3]
        range: [1.0e-6, 3.0e-4]   # bending lengths (B / (rho g))^(1/3) of 6-40 mm at 0.5 kg/m^2
        sampling: log_uniform
    effects:
      table_friction:
        unit: "1"
        description: Coulomb friction coefficient between cloth and table (static = kinetic); not coupled to stiffness
        default: 0.5
        range: [0.1, 1.0]
        bounds: [0.0, 3.0]
        separated_by: >-
          drags at two speeds: the cloth released from a fast drag slides v^2/(2 mu g) before it stops,
          which no stiffness mimics; under a slow drag the part on the table is held by friction alike
        separated_by_speeds: 3.0
      mass:
        unit: kg
        description: total mass of the cloth
        default: 0.03
        range: [0.01, 0.1]
        bounds: [0.001, 1.0]
        separated_by: >-
          no grasp: every force on the cloth but bending acts per unit mass (gravity, table friction, air
          damping; the gripper is a moving constraint) and its compliances are declared per unit mass, so
          only B / m enters the motion and the fitted stiffness absorbs a hidden mass (B / m kept); weigh the cloth
        absorbed_by: stiffness   # tests/sim/test_cloth.py: doubling B and m together changes nothing
      damping:
        unit: 1/s
        description: air damping of every particle's velocity
        default: 1.0
        range: [0.0, 10.0]
        bounds: [0.0, 100.0]
        separated_by: "drags at two speeds: air drag grows with speed, Coulomb friction does not"
        separated_by_speeds: 3.0
    geometry:
      size: {unit: m, description: side of the square cloth, bounds: [0.05, 1.0], range: [0.20, 0.30]}
      fold: {unit: "1", description: "share of one side folded over, when the cloth is laid folded", bounds: [0.0, 0.5], range: [0.15, 0.45]}
      crumple: {unit: "1", description: "share one side is compressed by in waves, when the cloth is laid crumpled", bounds: [0.0, 0.6], range: [0.1, 0.35]}
    interaction:
      sampler: grasp_drag
      push_length: [0.05, 0.20]   # the drag's length
      lift: [0.01, 0.05]
      start_clearance: 0.0        # the gripper closes on the cloth
      tool_speed: 0.1
      settle_time: 0.5
      frame_rate: 30
      workspace: [-0.35, 0.35, -0.225, 0.225]   # 70 cm x 45 cm table
    steps:
      tool_travel: 0.015
    graph:
      object_radius: 0.04
      object_neighbours: 8
      tool_radius: 0.03
      tool_neighbours: 10
    estimation:
      cost: chamfer
    profiles:
      tiny: {description: "tests: seconds", episodes: 4, pushes: 2,
             training: {epochs: 1, batch_size: 8}, model: {hidden: 16, propagation_steps: 1, mlp_layers: 1}}
      small: {description: "discovery tests: a model that learns something in a minute", episodes: 16, pushes: 3,
              training: {epochs: 6}, model: {hidden: 24, propagation_steps: 2, mlp_layers: 1}}
      quick: {description: "demo: minutes", episodes: 200, pushes: 5, training: {epochs: 20, threads: 1}}
      paper: {description: "the paper's scale", episodes: 1000, pushes: 5, training: {epochs: 30, threads: 1}}
