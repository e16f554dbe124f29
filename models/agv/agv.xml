<!--
  Tracked AGV (robot only). Menagerie layout: this file holds the robot, models/corridor/scene.xml
  holds the world and includes it. Units: SI. Angles: radians (compiler below).

  Body frame: origin on the floor under the centre of the track footprint; x forward, y left, z up.
  Each track is a box geom (its mass, footprint and wall contacts) that touches the floor through
  five sphere pads under its road wheels; the pads' surface velocity (geom_surfacevel, x component)
  is written by agvsim.plant.sim.Simulation from agvsim.plant.agv.TrackDrive; a surface moving -x pushes the
  body +x, so a track speed v is written as -v. See models/README.md for masses, inertia and how the tracks are approximated.
-->
<mujoco model="tracked_agv">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="agv">
      <geom contype="0" conaffinity="0" density="0"/>
      <site group="4" rgba="1 0.5 0 1"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="collision">
        <!-- bit 2: walls and obstacles only; never the floor -->
        <geom group="3" contype="2" conaffinity="2" rgba="0.5 0.5 0.5 0.3"/>
      </default>
      <default class="track">
        <!-- The track's body: its mass, its footprint and its contacts with walls and obstacles
             (bit 2). It never touches the floor: its pads do. -->
        <geom type="box" size="0.35 0.06 0.06" group="3" contype="2" conaffinity="2" condim="3"
              friction="1.0 0.005 0.0001" mass="6" rgba="0.12 0.12 0.12 1"/>
      </default>
      <default class="track_pad">
        <!-- The track's ground contact (bit 1: floor), one sphere under each of five road wheels,
             each the contact of a 0.14 m length of track: sphere-plane gives one contact point
             at the bottom of the sphere. Massless. A compliant, overdamped contact (solref,
             solimp; the floor in corridor/scene.xml has the same, so the mix is exact): the
             rubber pad and road-wheel suspension, which keeps the five sharing the load (with
             MuJoCo's default stiffness the static sinkage is 0.05 mm and turning chatter lifts
             pads off the floor). See models/README.md. The small non-zero surfacevel is what makes
             MuJoCo compile the surface-velocity code path in; it is overwritten at run time. -->
        <geom type="sphere" size="0.06" group="3" contype="1" conaffinity="1" condim="3"
              friction="1.0 0.005 0.0001" surfacevel="1e-6 0 0" density="0"
              solref="0.02 2" solimp="0.5 0.9 0.005" rgba="0.2 0.2 0.2 1"/>
      </default>
      <default class="rangefinder">
        <site type="cylinder" size="0.012 0.01"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="agv_body" rgba="0.95 0.55 0.1 1" specular="0.1"/>
    <material name="agv_dark" rgba="0.15 0.15 0.15 1" specular="0.1"/>
  </asset>

  <worldbody>
    <body name="agv" pos="0 0 0" childclass="agv">
      <freejoint name="agv_root"/>

      <!-- collision -->
      <geom name="track_left" class="track" pos="0 0.24 0.06"/>
      <geom name="track_right" class="track" pos="0 -0.24 0.06"/>
      <!-- ground contact: pads 0..4 from rear to front, under the road wheels -->
      <geom name="track_left_pad0" class="track_pad" pos="-0.28 0.24 0.06"/>
      <geom name="track_left_pad1" class="track_pad" pos="-0.14 0.24 0.06"/>
      <geom name="track_left_pad2" class="track_pad" pos="0 0.24 0.06"/>
      <geom name="track_left_pad3" class="track_pad" pos="0.14 0.24 0.06"/>
      <geom name="track_left_pad4" class="track_pad" pos="0.28 0.24 0.06"/>
      <geom name="track_right_pad0" class="track_pad" pos="-0.28 -0.24 0.06"/>
      <geom name="track_right_pad1" class="track_pad" pos="-0.14 -0.24 0.06"/>
      <geom name="track_right_pad2" class="track_pad" pos="0 -0.24 0.06"/>
      <geom name="track_right_pad3" class="track_pad" pos="0.14 -0.24 0.06"/>
      <geom name="track_right_pad4" class="track_pad" pos="0.28 -0.24 0.06"/>
      <geom name="chassis_collision" class="collision" type="box" size="0.33 0.18 0.11"
            pos="0 0 0.20" mass="45"/>
      <!-- visual (massless; the collision geoms and the mast carry the mass) -->
      <geom name="chassis_visual" class="visual" type="box" size="0.33 0.18 0.11" pos="0 0 0.20"
            material="agv_body"/>
      <geom name="mast" class="visual" type="cylinder" size="0.025 0.26" pos="-0.20 0 0.57"
            material="agv_dark" mass="1.5"/>
      <geom name="camera_housing" class="visual" type="cylinder" size="0.035 0.02" pos="-0.20 0 0.85"
            material="agv_dark" mass="0.5"/>

      <!-- lens centre 0.88 m above the floor, optical axis straight up (paper §2.2). MuJoCo looks
           along the camera's -z: xyaxes puts camera x on body +y and camera y on body +x, so -z is
           body +z (up). In the OpenCV-style camera frame (docs/architecture.md#frames: y and z
           negated) the image's v axis points backwards and u to the AGV's left. -->
      <camera name="fisheye_up" pos="-0.20 0 0.88" xyaxes="0 1 0 1 0 0" fovy="90"/>

      <site name="base" pos="0 0 0" size="0.01"/>
      <!-- range sensors look along their site's +z -->
      <site name="range_front" class="rangefinder" pos="0.36 0 0.20" zaxis="1 0 0"/>
      <site name="range_front_left" class="rangefinder" pos="0.34 0.16 0.20" zaxis="0.866 0.5 0"/>
      <site name="range_front_right" class="rangefinder" pos="0.34 -0.16 0.20" zaxis="0.866 -0.5 0"/>
      <site name="range_left" class="rangefinder" pos="0 0.31 0.20" zaxis="0 1 0"/>
      <site name="range_right" class="rangefinder" pos="0 -0.31 0.20" zaxis="0 -1 0"/>
    </body>
  </worldbody>

  <sensor>
    <!-- cutoff (the maximum range) is set per scenario by agvsim.plant.world -->
    <rangefinder name="range_front" site="range_front" cutoff="4"/>
    <rangefinder name="range_front_left" site="range_front_left" cutoff="4"/>
    <rangefinder name="range_front_right" site="range_front_right" cutoff="4"/>
    <rangefinder name="range_left" site="range_left" cutoff="4"/>
    <rangefinder name="range_right" site="range_right" cutoff="4"/>
    <velocimeter name="base_vel" site="base"/>
    <gyro name="base_gyro" site="base"/>
  </sensor>
</mujoco>
