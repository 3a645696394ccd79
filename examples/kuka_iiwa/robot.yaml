# Bring your own robot: pybullet_data's KUKA LBR iiwa 14 (7 DoF, STL collision meshes).
#   gym.make("touchloc/Recovery-v0", robot="examples/kuka_iiwa/robot.yaml")
# Every key is described in touchloc/meshes/robot.py; sections left out take their defaults.
# The values are a first guess for this arm (not tuned on it).
name: kuka_iiwa
urdf: pybullet_data:kuka_iiwa/model.urdf
sensor: panda  # the Panda's torque-sensor noise levels (meshes/sensors.yaml)
task:
  # the forearm and wrist, as on the shipped 7-DoF arms
  target_links: [lbr_iiwa_link_4, lbr_iiwa_link_5, lbr_iiwa_link_6, lbr_iiwa_link_7]
  # elbow bent, wrist tilted: the arm reaches forward instead of standing straight up
  q_center: [0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0]
  q_spread: [1.0, 0.4, 0.6, 0.5, 0.6, 0.5, 0.5]
  move: [1.0, 1.6]
  move_joints: [0, 1, 3, 5]
  nominal_speed: 0.6
  force_limit: 150.0
  max_episode_steps: 300
controller:
  max_speed: 0.8
localizer:
  surface: collision
  friction: 0.5
camera:
  target: [0.0, 0.0, 0.6]
  distance: 2.2
  yaw: 45.0
  pitch: -25.0
