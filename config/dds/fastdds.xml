<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant profile of the ehcascade_ros nodes (used when FASTRTPS_DEFAULT_PROFILES_FILE
     is not set; see the manual, "DDS on this machine", doc/realtime.md).

     Why: a reliable writer whose reader dies without saying goodbye (SIGKILL, a crash, a cable) keeps
     that reader until the reader's participant lease runs out, and meanwhile every publish on the
     topic costs far more: measured here, the plant at 2 kHz took 4 to 7 s for the 2000 samples after
     the force loop was killed (Fast DDS's default lease, 20 s). With a 5 s lease the dead reader is
     dropped within 5 s. 5 s is an estimate: a 2 s lease (announced every 0.5 s) lost live
     participants on a loaded 2-core machine (a plant at 2 kHz in real time, its /diagnostics not
     reaching the recorder); announced every second, 5 s leaves four announcements of slack. -->
<dds xmlns="http://www.eprosima.com/XMLSchemaRemote">
  <profiles>
    <participant profile_name="ehcascade_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>5</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec><nanosec>0</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
