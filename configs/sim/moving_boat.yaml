# A boat under way at 1 m/s in a moderate sea with a breeze and gusts.
seed: 1
boat: {north_m: 6.0, east_m: 3.0, heading_deg: 60.0, motion: straight, speed_m_s: 1.0}
sea: {state: 3}
wind: {speed_m_s: 4.0, from_deg: 250.0, gust_sigma_m_s: 0.8}
