"""Plant block (Fig. 5, right): the MuJoCo model and the soil contact of eq. (10)-(11)."""
