# cf-overtake on-board policy: a Crazyflie firmware out-of-tree app.
#
#   make CRAZYFLIE_BASE=/path/to/crazyflie-firmware      # with its submodules
#
# src/ holds the app and the policy that scripts/export_onboard.py --app wrote.
CRAZYFLIE_BASE ?= ../crazyflie-firmware
OOT_CONFIG := $(PWD)/app-config
include $(CRAZYFLIE_BASE)/tools/make/oot.mk
