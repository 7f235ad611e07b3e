# cf-overtake on-board policy: a Crazyflie firmware out-of-tree app.
#
#   make -C OUT/app CRAZYFLIE_BASE=/path/to/crazyflie-firmware   # with its submodules
#
# src/ holds the app and the policy that scripts/export_onboard.py --app wrote.
CRAZYFLIE_BASE ?= ../crazyflie-firmware
# CURDIR, not PWD: right under `make -C OUT/app` too
OOT := $(CURDIR)
OOT_CONFIG := $(CURDIR)/app-config
include $(CRAZYFLIE_BASE)/tools/make/oot.mk
