<mujoco model="schunk">
  <compiler angle="radian"/>

  <option timestep="0.005" integrator="implicitfast"/>

  <size nkey="1"/>

  <worldbody>
    <body name="palm" pos="-0.022 0 -0.055" gravcomp="1">
      <joint name="hand_free" type="free"/>
      <geom name="palm_box0" size="0.0235 0.0335 0.045" pos="-0.0015 0.0025 0.045" type="box" rgba="0.55 0.55 0.6 1"/>
      <site name="kp_palm_root" size="0.004" group="4"/>
      <site name="kp_palm_centre" size="0.004" pos="0.022 0 0.055" group="4"/>
      <body name="pinky_link0" pos="-0.0131 -0.0438 0.0935" quat="1 5e-05 0 0" gravcomp="1">
        <joint name="pinky_j0" range="0 0.58294" armature="0.001" damping="0.1" axis="1 0.0001 -1e-08" limited="true"/>
        <joint name="pinky_j1" range="0 0.98262" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
        <geom name="pinky_link0_col" size="0.0095 0.02225" pos="0 0 0.02225" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
        <body name="pinky_link1" pos="0 0 0.0445" gravcomp="1">
          <joint name="pinky_j2" range="0 1.33343" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="pinky_link1_col" size="0.0095 0.011" pos="0 0 0.011" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
          <site name="kp_pinky_middle" size="0.003" pos="0 0 0.011" group="4"/>
          <body name="pinky_link2" pos="0 0 0.022" gravcomp="1">
            <joint name="pinky_j3" range="0 1.39626" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="pinky_link2_col" size="0.0095 0.00645" pos="0 0 0.00645" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
            <site name="kp_pinky_tip" size="0.003" pos="0 0 0.0129" group="4"/>
          </body>
        </body>
      </body>
      <body name="ring_link0" pos="-0.0131 -0.0223 0.103" quat="1 5e-05 0 0" gravcomp="1">
        <joint name="ring_j0" range="0 0.287979" armature="0.001" damping="0.1" axis="1 0.0001 -1e-08" limited="true"/>
        <joint name="ring_j1" range="0 0.98262" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
        <geom name="ring_link0_col" size="0.0095 0.025" pos="0 0 0.025" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
        <body name="ring_link1" pos="0 0 0.05" gravcomp="1">
          <joint name="ring_j2" range="0 1.33343" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="ring_link1_col" size="0.0095 0.016" pos="0 0 0.016" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
          <site name="kp_ring_middle" size="0.003" pos="0 0 0.016" group="4"/>
          <body name="ring_link2" pos="0 0 0.032" gravcomp="1">
            <joint name="ring_j3" range="0 1.39452" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="ring_link2_col" size="0.0095 0.00645" pos="0 0 0.00645" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
            <site name="kp_ring_tip" size="0.003" pos="0 0 0.0129" group="4"/>
          </body>
        </body>
      </body>
      <body name="middle_link0" pos="-0.0131 0 0.11" quat="1 0 5e-05 0" gravcomp="1">
        <joint name="middle_j0" range="0 0.799361" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
        <geom name="middle_link0_col" size="0.0095 0.025" pos="0 0 0.025" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
        <body name="middle_link1" pos="0 0 0.05" gravcomp="1">
          <joint name="middle_j1" range="0 1.33343" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="middle_link1_col" size="0.0095 0.016" pos="0 0 0.016" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
          <site name="kp_middle_middle" size="0.003" pos="0 0 0.016" group="4"/>
          <body name="middle_link2" pos="0 0 0.032" gravcomp="1">
            <joint name="middle_j2" range="0 1.33343" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="middle_link2_col" size="0.0095 0.00645" pos="0 0 0.00645" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
            <site name="kp_middle_tip" size="0.003" pos="0 0 0.0129" group="4"/>
          </body>
        </body>
      </body>
      <body name="index_link0" pos="-0.0131 0.025 0.11" quat="1 0 5e-05 0" gravcomp="1">
        <joint name="index_j0" range="0 0.287979" armature="0.001" damping="0.1" axis="-1 0.0001 0" limited="true"/>
        <joint name="index_j1" range="0 0.799361" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
        <geom name="index_link0_col" size="0.0095 0.024" pos="0 0 0.024" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
        <body name="index_link1" pos="0 0 0.048" gravcomp="1">
          <joint name="index_j2" range="0 1.33343" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="index_link1_col" size="0.0095 0.013" pos="0 0 0.013" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
          <site name="kp_index_middle" size="0.003" pos="0 0 0.013" group="4"/>
          <body name="index_link2" pos="0 0 0.026" gravcomp="1">
            <joint name="index_j3" range="0 1.39452" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="index_link2_col" size="0.0095 0.0065" pos="0 0 0.0065" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
            <site name="kp_index_tip" size="0.003" pos="0 0 0.013" group="4"/>
          </body>
        </body>
      </body>
      <body name="thumb_link0" pos="0.0131 0.0169 0" quat="0.701095 -0.0923226 0.0922611 -0.701021" gravcomp="1">
        <joint name="thumb_j0" range="0 0.987856" armature="0.001" damping="0.1" axis="0 0 -1" limited="true"/>
        <geom name="thumb_link0_col" size="0.011 0.023" pos="0 0 0.023" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
        <body name="thumb_link1" pos="0 0 0.046" quat="0.884592 5.70119e-05 -0.466366 3.00579e-05" gravcomp="1">
          <joint name="thumb_j1" range="0 0.970403" armature="0.001" damping="0.1" axis="4.07192e-05 1 2.84303e-05" limited="true"/>
          <geom name="thumb_link1_col" size="0.011 0.02425" pos="0 0 0.02425" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
          <body name="thumb_link2" pos="0 0 0.0485" gravcomp="1">
            <joint name="thumb_j2" range="0 0.984366" armature="0.001" damping="0.1" axis="4.07192e-05 1 2.84303e-05" limited="true"/>
            <geom name="thumb_link2_col" size="0.011 0.015" pos="0 0 0.015" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
            <site name="kp_thumb_middle" size="0.003" pos="0 0 0.015" group="4"/>
            <body name="thumb_link3" pos="0 0 0.03" gravcomp="1">
              <joint name="thumb_j3" range="0 1.40674" armature="0.001" damping="0.1" axis="4.07192e-05 1 2.84303e-05" limited="true"/>
              <geom name="thumb_link3_col" size="0.011 0.0084" pos="0 0 0.0084" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
              <site name="kp_thumb_tip" size="0.003" pos="0 0 0.0168" group="4"/>
            </body>
          </body>
        </body>
      </body>
      <body name="palm_frame" pos="0.022 0 0.055" gravcomp="1">
        <site name="palm_frame" size="0.004" group="4"/>
      </body>
    </body>
    <body name="wrist_target" mocap="true">
      <site name="wrist_target" group="4"/>
    </body>
  </worldbody>

  <contact>
    <exclude name="rest_palm_thumb_link1" body1="palm" body2="thumb_link1"/>
  </contact>

  <equality>
    <weld name="wrist_weld" body1="wrist_target" body2="palm_frame" relpose="0 0 0 1 0 0 0" solref="0.01"/>
  </equality>

  <actuator>
    <general name="act_pinky_j0" joint="pinky_j0" ctrlrange="0 0.58294" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_pinky_j1" joint="pinky_j1" ctrlrange="0 0.98262" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_pinky_j2" joint="pinky_j2" ctrlrange="0 1.33343" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_pinky_j3" joint="pinky_j3" ctrlrange="0 1.39626" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j0" joint="ring_j0" ctrlrange="0 0.287979" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j1" joint="ring_j1" ctrlrange="0 0.98262" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j2" joint="ring_j2" ctrlrange="0 1.33343" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j3" joint="ring_j3" ctrlrange="0 1.39452" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j0" joint="middle_j0" ctrlrange="0 0.799361" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j1" joint="middle_j1" ctrlrange="0 1.33343" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j2" joint="middle_j2" ctrlrange="0 1.33343" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j0" joint="index_j0" ctrlrange="0 0.287979" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j1" joint="index_j1" ctrlrange="0 0.799361" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j2" joint="index_j2" ctrlrange="0 1.33343" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j3" joint="index_j3" ctrlrange="0 1.39452" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j0" joint="thumb_j0" ctrlrange="0 0.987856" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j1" joint="thumb_j1" ctrlrange="0 0.970403" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j2" joint="thumb_j2" ctrlrange="0 0.984366" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j3" joint="thumb_j3" ctrlrange="0 1.40674" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
  </actuator>

  <keyframe>
    <key name="rest"/>
  </keyframe>
</mujoco>
