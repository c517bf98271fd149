"""fjr_plant: the simulated plant -- model, integrator, PlantCore, fjr/SimPlant, its node."""
