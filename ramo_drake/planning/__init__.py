"""Sense-plan-act motions, the baseline the reactive controller is measured against:
clearance of the arm to the cloud, joint paths planned by OMPL, their timing by
Drake's Toppra."""
