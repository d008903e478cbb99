<!-- A MuJoCo world for uav_rl: static box, cylinder and capsule geoms are its obstacles (boxes
     may turn about the vertical), the floor plane's half size (12 m) is the arena, sites named
     train* / test* are the start/goal rectangles. The crate on a free joint moves, so it is no
     part of the world. -->
<mujoco model="warehouse">
  <compiler angle="degree"/>
  <asset>
    <material name="shelf" rgba="0.6 0.45 0.3 1"/>
  </asset>
  <worldbody>
    <light pos="0 0 20" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="12 12 0.1" rgba="0.5 0.5 0.5 1"/>
    <body name="shelves" pos="0 0 0">
      <geom name="shelf_w" type="box" pos="-5 2 1.5" size="0.5 4 1.5" material="shelf"/>
      <geom name="shelf_e" type="box" pos="5 -2 1.5" size="0.5 4 1.5" material="shelf"/>
      <geom name="shelf_mid" type="box" pos="0 0 2" size="2 0.5 2" euler="0 0 30" material="shelf"/>
    </body>
    <geom name="tank" type="cylinder" pos="0 6 2" size="1 2" rgba="0.3 0.4 0.6 1"/>
    <geom name="post" type="capsule" fromto="0 -6 0 0 -6 3.5" size="0.4" rgba="0.3 0.4 0.6 1"/>
    <body name="crate" pos="8 8 0.5">
      <freejoint/>
      <geom type="box" size="0.5 0.5 0.5" rgba="0.8 0.6 0.2 1"/>
    </body>
    <site name="train_west" type="box" pos="-9.5 -8 0.01" size="1 1 0.01" rgba="1 0 0 0.3"/>
    <site name="train_east" type="box" pos="9.5 8 0.01" size="1 1 0.01" rgba="1 0 0 0.3"/>
    <site name="test_south" type="box" pos="8 -9.5 0.01" size="1 1 0.01" rgba="0 0 1 0.3"/>
    <site name="test_north" type="box" pos="-8 9.5 0.01" size="1 1 0.01" rgba="0 0 1 0.3"/>
  </worldbody>
</mujoco>
