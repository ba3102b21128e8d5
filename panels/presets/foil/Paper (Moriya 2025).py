import bpy
scene = bpy.context.scene

scene.ffmg.subdivision_level = 3
scene.ffmg.pr_in = 0.5
scene.ffmg.pr_out = 1.0
scene.ffmg.pressure_scaling_factor = 10.0
scene.ffmg.pressure_mode = 'GLOBAL_COM'
scene.ffmg.pressure_increment = 0.03
scene.ffmg.snapping_tolerance = 0.02
scene.ffmg.max_nn_snapping_iterations = 5
scene.ffmg.deformation_tolerance = 1e-05
scene.ffmg.m_tol = 0.016
scene.ffmg.deformation_max_iterations = 200
scene.ffmg.dt = 0.03
scene.ffmg.adaptive_time_step = False
scene.ffmg.smoothing_iterations = 1
scene.ffmg.smoothing_tol = 0.02
scene.ffmg.damping_factor = 1.0
scene.ffmg.apply_snapping = True
scene.ffmg.stiffness = 0.01
scene.ffmg.strain_factor = 10.0
scene.ffmg.max_strain = 0.7
scene.ffmg.distance_factor_strength = 1.0
