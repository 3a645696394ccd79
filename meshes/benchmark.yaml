# The recovery benchmark v1's rules (touchloc.meshes.benchmark; used by touchloc.envs.task).
# Values are from the sources named beside them, or marked "model choice". The v0 ids use
# none of this: they keep their original rules (ideal-sensing variant).

success:
  settle_speed: 0.05  # rad/s: every joint slower than this counts as settled (model choice)
  settle_time: 0.2    # s held at the goal, settled and out of contact (model choice)
separation_time: 0.02  # s out of contact before a new touch counts as a re-contact (one control step; model choice)

# What an obstacle is: with probability human_share a human body region, else an object.
# Each contact class gives the contact stiffness (N/m) PyBullet's compliant contact uses, and
# the force limits (N) that count as damage.
contact:
  human_share: 0.5  # model choice
  # ISO/TS 15066:2016 Annex A: transient contacts (< 0.5 s) may reach twice the quasi-static
  # limit of the region; longer contacts are held to the quasi-static limit.
  transient_factor: 2.0
  transient_time: 0.5
  # contact damping c = 2 ζ sqrt(k m) with ζ drawn in damping_ratio and m = damping_mass
  # (kg, about a link's effective mass at the contact): model choice, no standard gives it.
  # Light on purpose: a linear dashpot's force jumps by c·v at the first touch, which soft
  # tissue (Hunt–Crossley-like, force growing with penetration) does not do.
  damping_ratio: [0.05, 0.2]
  damping_mass: 1.0
  # ISO/TS 15066:2016 Annex A: effective spring constant K (N/mm in the TS, N/m here) and
  # maximum permissible quasi-static force (N) per body region. Skull, face and neck are left
  # out: the TS allows them no transient contact, and an arm's links do not reach them in
  # these tasks.
  regions:
    back_shoulders: {stiffness: 35000.0, force: 210.0}
    chest: {stiffness: 25000.0, force: 140.0}
    abdomen: {stiffness: 10000.0, force: 110.0}
    pelvis: {stiffness: 25000.0, force: 180.0}
    upper_arm_elbow: {stiffness: 30000.0, force: 150.0}
    lower_arm_wrist: {stiffness: 40000.0, force: 160.0}
    hand_fingers: {stiffness: 75000.0, force: 140.0}
    thigh_knee: {stiffness: 50000.0, force: 220.0}
    lower_leg: {stiffness: 60000.0, force: 130.0}
  # An object (furniture, a fixture): the contact's compliance is then the robot's own, which
  # the simulated joints (rigid) do not have: a joint stiffness of about 1.5e4 N·m/rad
  # (DLR LWR-III, Albu-Schäffer, Ott & Hirzinger, IJRR 2007) seen at a lever of 0.3–0.8 m is
  # k = K/r² ≈ 2.3e4–1.7e5 N/m; drawn log-uniform in this range. Its force limit is the
  # robot's task.force_limit (for the robot, not the object), with no transient allowance.
  object_stiffness: [25000.0, 200000.0]

# The approach: the nominal motion's peak joint speed is the robot's task.nominal_speed times a
# factor drawn uniform in this range (model choice: collisions happen at every speed a task uses).
speed_scale: [0.5, 1.5]

# difficulty=... of the v1 envs. size: obstacle dimension range (m; null: the robot's
# task.obstacle.size); elongation: one dimension of boxes and cylinders stretched by a factor
# drawn in this range (capped at size's max); clearance: start/goal clearance from the
# obstacle (m; null: the robot's); s_hit: where on the path the obstacle is placed (path
# fraction); sensor: the torque-sensor preset (null: the robot's).
difficulty:
  nominal: {size: null, elongation: [1.0, 1.0], clearance: null, s_hit: [0.3, 0.7], sensor: null}
  hard: {size: [0.04, 0.40], elongation: [1.0, 3.0], clearance: 0.01, s_hit: [0.5, 0.8], sensor: harsh}

# The retreat task (touchloc/<Robot>Retreat-v1): from the moment of detection, get the arm a
# true clearance from the obstacle within the horizon, never touching it again, force under
# the limits throughout. Issue 17's definition: 5 cm within "a second or two"; 1.5 s is the
# model choice between them. Steps are the envs' 20 ms control steps, as in robot.yaml's
# task.max_episode_steps.
retreat:
  clearance: 0.05         # m
  max_episode_steps: 75   # 1.5 s
