# safety-fit-success-model preset for the door scene: observation.state = [ee_x, ee_y, ee_z, ...].
ee_pos_state_indices: [0, 1, 2]
max_components: 6
seed: 0
