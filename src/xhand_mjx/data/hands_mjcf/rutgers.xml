<mujoco model="rutgers">
  <compiler angle="radian"/>

  <option timestep="0.005" integrator="implicitfast"/>

  <size nkey="1"/>

  <worldbody>
    <body name="palm" pos="-0.008 -0.002 -0.046" gravcomp="1">
      <joint name="hand_free" type="free"/>
      <geom name="palm_box0" size="0.008 0.041 0.0485" pos="0 0.002 0.0395" type="box" rgba="0.55 0.55 0.6 1"/>
      <site name="kp_palm_root" size="0.004" group="4"/>
      <site name="kp_palm_centre" size="0.004" pos="0.008 0.002 0.046" group="4"/>
      <body name="pinky_link0" pos="0 -0.0292 0.0911" gravcomp="1">
        <joint name="pinky_j0" range="0 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
        <joint name="pinky_j1" range="-0.174533 0.174533" armature="0.001" damping="0.1" axis="-1 0 0" limited="true"/>
        <geom name="pinky_link0_col" size="0.0079 0.0197" pos="0 0 0.0197" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
        <body name="pinky_link1" pos="0 0 0.0394" gravcomp="1">
          <joint name="pinky_j2" range="0 1.74533" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="pinky_link1_col" size="0.0079 0.01945" pos="0 0 0.01945" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
          <site name="kp_pinky_middle" size="0.003" pos="0 0 0.01945" group="4"/>
          <body name="pinky_link2" pos="0 0 0.0389" gravcomp="1">
            <joint name="pinky_j3" range="0 1.74533" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="pinky_link2_col" size="0.0079 0.01195" pos="0 0 0.01195" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
            <site name="kp_pinky_tip" size="0.003" pos="0 0 0.0239" group="4"/>
          </body>
        </body>
      </body>
      <body name="ring_link0" pos="0 -0.0102 0.0911" gravcomp="1">
        <joint name="ring_j0" range="0 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
        <joint name="ring_j1" range="-0.174533 0.174533" armature="0.001" damping="0.1" axis="-1 0 0" limited="true"/>
        <geom name="ring_link0_col" size="0.0079 0.0197" pos="0 0 0.0197" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
        <body name="ring_link1" pos="0 0 0.0394" gravcomp="1">
          <joint name="ring_j2" range="0 1.74533" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="ring_link1_col" size="0.0079 0.01945" pos="0 0 0.01945" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
          <site name="kp_ring_middle" size="0.003" pos="0 0 0.01945" group="4"/>
          <body name="ring_link2" pos="0 0 0.0389" gravcomp="1">
            <joint name="ring_j3" range="0 1.74533" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="ring_link2_col" size="0.0079 0.01195" pos="0 0 0.01195" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
            <site name="kp_ring_tip" size="0.003" pos="0 0 0.0239" group="4"/>
          </body>
        </body>
      </body>
      <body name="middle_link0" pos="0 0.0114 0.0911" gravcomp="1">
        <joint name="middle_j0" range="0 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
        <joint name="middle_j1" range="-0.174533 0.174533" armature="0.001" damping="0.1" axis="-1 0 0" limited="true"/>
        <geom name="middle_link0_col" size="0.0079 0.0197" pos="0 0 0.0197" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
        <body name="middle_link1" pos="0 0 0.0394" gravcomp="1">
          <joint name="middle_j2" range="0 1.74533" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="middle_link1_col" size="0.0079 0.01945" pos="0 0 0.01945" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
          <site name="kp_middle_middle" size="0.003" pos="0 0 0.01945" group="4"/>
          <body name="middle_link2" pos="0 0 0.0389" gravcomp="1">
            <joint name="middle_j3" range="0 1.74533" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="middle_link2_col" size="0.0079 0.01195" pos="0 0 0.01195" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
            <site name="kp_middle_tip" size="0.003" pos="0 0 0.0239" group="4"/>
          </body>
        </body>
      </body>
      <body name="index_link0" pos="0 0.033 0.0911" gravcomp="1">
        <joint name="index_j0" range="0 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
        <joint name="index_j1" range="-0.174533 0.174533" armature="0.001" damping="0.1" axis="-1 0 0" limited="true"/>
        <geom name="index_link0_col" size="0.0079 0.0197" pos="0 0 0.0197" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
        <body name="index_link1" pos="0 0 0.0394" gravcomp="1">
          <joint name="index_j2" range="0 1.74533" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="index_link1_col" size="0.0079 0.01945" pos="0 0 0.01945" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
          <site name="kp_index_middle" size="0.003" pos="0 0 0.01945" group="4"/>
          <body name="index_link2" pos="0 0 0.0389" gravcomp="1">
            <joint name="index_j3" range="0 1.74533" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="index_link2_col" size="0.0079 0.01195" pos="0 0 0.01195" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
            <site name="kp_index_tip" size="0.003" pos="0 0 0.0239" group="4"/>
          </body>
        </body>
      </body>
      <body name="thumb_link0" pos="0.0088 0.0495 0.0591" quat="0.877323 -0.403172 0.153967 -0.209883" gravcomp="1">
        <joint name="thumb_j0" range="0 0.523599" armature="0.001" damping="0.1" axis="-2.10718e-05 1 2.25809e-05" limited="true"/>
        <joint name="thumb_j1" range="-0.523599 0.523599" armature="0.001" damping="0.1" axis="-1 0 -3.18297e-05" limited="true"/>
        <geom name="thumb_link0_col" size="0.0079 0.0197" pos="0 0 0.0197" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
        <site name="kp_thumb_middle" size="0.003" pos="0 0 0.0197" group="4"/>
        <body name="thumb_link1" pos="0 0 0.0394" gravcomp="1">
          <joint name="thumb_j2" range="0 1.5708" armature="0.001" damping="0.1" axis="-2.10718e-05 1 2.25809e-05" limited="true"/>
          <geom name="thumb_link1_col" size="0.0079 0.0151" pos="0 0 0.0151" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
          <site name="kp_thumb_tip" size="0.003" pos="0 0 0.0302" group="4"/>
        </body>
      </body>
      <body name="palm_frame" pos="0.008 0.002 0.046" gravcomp="1">
        <site name="palm_frame" size="0.004" group="4"/>
      </body>
    </body>
    <body name="wrist_target" mocap="true">
      <site name="wrist_target" group="4"/>
    </body>
  </worldbody>

  <equality>
    <weld name="wrist_weld" body1="wrist_target" body2="palm_frame" relpose="0 0 0 1 0 0 0" solref="0.01"/>
  </equality>

  <actuator>
    <general name="act_pinky_j0" joint="pinky_j0" ctrlrange="0 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_pinky_j1" joint="pinky_j1" ctrlrange="-0.174533 0.174533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_pinky_j2" joint="pinky_j2" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_pinky_j3" joint="pinky_j3" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j0" joint="ring_j0" ctrlrange="0 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j1" joint="ring_j1" ctrlrange="-0.174533 0.174533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j2" joint="ring_j2" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j3" joint="ring_j3" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j0" joint="middle_j0" ctrlrange="0 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j1" joint="middle_j1" ctrlrange="-0.174533 0.174533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j2" joint="middle_j2" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j3" joint="middle_j3" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j0" joint="index_j0" ctrlrange="0 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j1" joint="index_j1" ctrlrange="-0.174533 0.174533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j2" joint="index_j2" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j3" joint="index_j3" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j0" joint="thumb_j0" ctrlrange="0 0.523599" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j1" joint="thumb_j1" ctrlrange="-0.523599 0.523599" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j2" joint="thumb_j2" ctrlrange="0 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
  </actuator>

  <keyframe>
    <key name="rest"/>
  </keyframe>
</mujoco>
