"""The solid phase: DEM spheres with spring-dashpot contacts, walls and periodic ends."""
