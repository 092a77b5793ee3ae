<mujoco model="allegro">
  <compiler angle="radian"/>

  <option timestep="0.005" integrator="implicitfast"/>

  <size nkey="1"/>

  <worldbody>
    <body name="palm" pos="-0.0204 0 -0.05" gravcomp="1">
      <joint name="hand_free" type="free"/>
      <geom name="palm_box0" size="0.0204 0.05325 0.0475" pos="0 -0.00325 0.0475" type="box" rgba="0.55 0.55 0.6 1"/>
      <site name="kp_palm_root" size="0.004" group="4"/>
      <site name="kp_palm_centre" size="0.004" pos="0.0204 0 0.05" group="4"/>
      <body name="ring_link0" pos="0.0093 -0.0435 0.0935" quat="0.999049 0.0435914 0 0" gravcomp="1">
        <joint name="ring_j0" range="-0.469494 0.469494" armature="0.001" damping="0.1" axis="0 -9.9619e-05 1" limited="true"/>
        <geom name="ring_link0_col" size="0.011 0.0082" pos="0 0 0.0082" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
        <body name="ring_link1" pos="0 0 0.0164" quat="1 4.98095e-05 0 0" gravcomp="1">
          <joint name="ring_j1" range="-0.195477 1.60919" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="ring_link1_col" size="0.011 0.027" pos="0 0 0.027" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
          <body name="ring_link2" pos="0 0 0.054" gravcomp="1">
            <joint name="ring_j2" range="-0.174533 1.70868" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="ring_link2_col" size="0.011 0.0192" pos="0 0 0.0192" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
            <site name="kp_ring_middle" size="0.003" pos="0 0 0.0192" group="4"/>
            <body name="ring_link3" pos="0 0 0.0384" quat="1 -4.98095e-05 0 0" gravcomp="1">
              <joint name="ring_j3" range="-0.226893 1.61792" armature="0.001" damping="0.1" axis="0 1 9.9619e-05" limited="true"/>
              <geom name="ring_link3_col" size="0.011 0.015" pos="0 0 0.015" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
              <site name="kp_ring_tip" size="0.003" pos="0 0 0.03" group="4"/>
            </body>
          </body>
        </body>
      </body>
      <body name="middle_link0" pos="0.0093 0 0.0957" gravcomp="1">
        <joint name="middle_j0" range="-0.469494 0.469494" armature="0.001" damping="0.1" limited="true"/>
        <geom name="middle_link0_col" size="0.011 0.0082" pos="0 0 0.0082" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
        <body name="middle_link1" pos="0 0 0.0164" gravcomp="1">
          <joint name="middle_j1" range="-0.195477 1.60919" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="middle_link1_col" size="0.011 0.027" pos="0 0 0.027" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
          <body name="middle_link2" pos="0 0 0.054" gravcomp="1">
            <joint name="middle_j2" range="-0.174533 1.70868" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="middle_link2_col" size="0.011 0.0192" pos="0 0 0.0192" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
            <site name="kp_middle_middle" size="0.003" pos="0 0 0.0192" group="4"/>
            <body name="middle_link3" pos="0 0 0.0384" gravcomp="1">
              <joint name="middle_j3" range="-0.226893 1.61792" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
              <geom name="middle_link3_col" size="0.011 0.015" pos="0 0 0.015" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
              <site name="kp_middle_tip" size="0.003" pos="0 0 0.03" group="4"/>
            </body>
          </body>
        </body>
      </body>
      <body name="index_link0" pos="0.0093 0.0435 0.0935" quat="0.999049 -0.0435914 0 0" gravcomp="1">
        <joint name="index_j0" range="-0.469494 0.469494" armature="0.001" damping="0.1" axis="0 9.9619e-05 1" limited="true"/>
        <geom name="index_link0_col" size="0.011 0.0082" pos="0 0 0.0082" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
        <body name="index_link1" pos="0 0 0.0164" quat="1 -4.98095e-05 0 0" gravcomp="1">
          <joint name="index_j1" range="-0.195477 1.60919" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="index_link1_col" size="0.011 0.027" pos="0 0 0.027" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
          <body name="index_link2" pos="0 0 0.054" gravcomp="1">
            <joint name="index_j2" range="-0.174533 1.70868" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="index_link2_col" size="0.011 0.0192" pos="0 0 0.0192" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
            <site name="kp_index_middle" size="0.003" pos="0 0 0.0192" group="4"/>
            <body name="index_link3" pos="0 0 0.0384" quat="1 4.98095e-05 0 0" gravcomp="1">
              <joint name="index_j3" range="-0.226893 1.61792" armature="0.001" damping="0.1" axis="0 1 -9.9619e-05" limited="true"/>
              <geom name="index_link3_col" size="0.011 0.015" pos="0 0 0.015" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
              <site name="kp_index_tip" size="0.003" pos="0 0 0.03" group="4"/>
            </body>
          </body>
        </body>
      </body>
      <body name="thumb_link0" pos="-0.0089 0.0193 0.049" quat="-0.282122 0.674572 0.598746 0.326901" gravcomp="1">
        <joint name="thumb_j0" range="0.263545 1.39626" armature="0.001" damping="0.1" axis="-0.830262 0 0.557373" limited="true"/>
        <geom name="thumb_link0_col" size="0.011 0.0242" pos="0 0 0.0242" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
        <body name="thumb_link1" pos="0 0 0.0484" quat="0.954754 0.0595685 0.290805 -0.0181373" gravcomp="1">
          <joint name="thumb_j1" range="-0.10472 1.16239" armature="0.001" damping="0.1" axis="-9.9619e-05 0 1" limited="true"/>
          <geom name="thumb_link1_col" size="0.011 0.00885" pos="0 0 0.00885" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
          <body name="thumb_link2" pos="0 0 0.0177" quat="1 0 -4.98095e-05 0" gravcomp="1">
            <joint name="thumb_j2" range="-0.188496 1.6441" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="thumb_link2_col" size="0.011 0.0257" pos="0 0 0.0257" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
            <site name="kp_thumb_middle" size="0.003" pos="0 0 0.0257" group="4"/>
            <body name="thumb_link3" pos="0 0 0.0514" gravcomp="1">
              <joint name="thumb_j3" range="-0.162316 1.71915" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
              <geom name="thumb_link3_col" size="0.011 0.022" pos="0 0 0.022" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
              <site name="kp_thumb_tip" size="0.003" pos="0 0 0.044" group="4"/>
            </body>
          </body>
        </body>
      </body>
      <body name="palm_frame" pos="0.0204 0 0.05" gravcomp="1">
        <site name="palm_frame" size="0.004" group="4"/>
      </body>
    </body>
    <body name="wrist_target" mocap="true">
      <site name="wrist_target" group="4"/>
    </body>
  </worldbody>

  <contact>
    <exclude name="rest_palm_thumb_link1" body1="palm" body2="thumb_link1"/>
    <exclude name="rest_thumb_link0_thumb_link2" body1="thumb_link0" body2="thumb_link2"/>
  </contact>

  <equality>
    <weld name="wrist_weld" body1="wrist_target" body2="palm_frame" relpose="0 0 0 1 0 0 0" solref="0.01"/>
  </equality>

  <actuator>
    <general name="act_ring_j0" joint="ring_j0" ctrlrange="-0.469494 0.469494" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j1" joint="ring_j1" ctrlrange="-0.195477 1.60919" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j2" joint="ring_j2" ctrlrange="-0.174533 1.70868" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j3" joint="ring_j3" ctrlrange="-0.226893 1.61792" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j0" joint="middle_j0" ctrlrange="-0.469494 0.469494" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j1" joint="middle_j1" ctrlrange="-0.195477 1.60919" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j2" joint="middle_j2" ctrlrange="-0.174533 1.70868" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j3" joint="middle_j3" ctrlrange="-0.226893 1.61792" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j0" joint="index_j0" ctrlrange="-0.469494 0.469494" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j1" joint="index_j1" ctrlrange="-0.195477 1.60919" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j2" joint="index_j2" ctrlrange="-0.174533 1.70868" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j3" joint="index_j3" ctrlrange="-0.226893 1.61792" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j0" joint="thumb_j0" ctrlrange="0.263545 1.39626" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j1" joint="thumb_j1" ctrlrange="-0.10472 1.16239" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j2" joint="thumb_j2" ctrlrange="-0.188496 1.6441" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j3" joint="thumb_j3" ctrlrange="-0.162316 1.71915" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
  </actuator>

  <keyframe>
    <key name="rest" qpos="-0.0204 0 -0.05 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0.263545 0 0 0" ctrl="0 0 0 0 0 0 0 0 0 0 0 0 0.263545 0 0 0"/>
  </keyframe>
</mujoco>
