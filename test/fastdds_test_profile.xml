<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS discovery for the test suite only (test/conftest.py points
  FASTRTPS_DEFAULT_PROFILES_FILE here unless the environment already names a file).
  A participant announces itself more often, so two processes started together find each
  other sooner; nothing else changes (the lease duration stays Fast DDS's 20 s, so what a
  dead node leaves behind lasts as long as on a user's machine).
  Measured with benchmarks/discovery.py: see docs (benchmarks) for the figures.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="fourwd_sim_tests" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>20</count>
              <period><sec>0</sec><nanosec>50000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
